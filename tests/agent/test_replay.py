"""The split replay buffer: which side an experience goes to, and batches half from each."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.replay import SplitReplayBuffer
from agent.state import GRID_SHAPE


def obs(value: float) -> dict[str, np.ndarray]:
    return {
        "grid": np.full(GRID_SHAPE, value, dtype=np.float32),
        "vector": np.full(3, value, dtype=np.float32),
    }


def fill(buffer: SplitReplayBuffer, keep: int, change: int) -> None:
    for i in range(keep):
        buffer.add(obs(i), 0, float(i), obs(i + 1), False)
    for i in range(change):
        buffer.add(obs(-i), 1 + i % 2, -float(i), obs(-i - 1), i % 5 == 0)


def test_experiences_go_to_the_side_of_their_action() -> None:
    buffer = SplitReplayBuffer(100)
    fill(buffer, keep=7, change=4)
    assert (buffer.keep.size, buffer.change.size, len(buffer)) == (7, 4, 11)
    assert set(buffer.keep.action[:7].tolist()) == {0}
    assert set(buffer.change.action[:4].tolist()) == {1, 2}


def test_batch_is_half_keep_half_change() -> None:
    buffer = SplitReplayBuffer(1000)
    fill(buffer, keep=500, change=50)
    batch = buffer.sample(64, np.random.default_rng(0))
    assert batch.grid.shape == (64, *GRID_SHAPE)
    assert int((batch.action == 0).sum()) == 32
    assert int((batch.action != 0).sum()) == 32


def test_one_side_short_or_empty_is_topped_up_by_the_other() -> None:
    buffer = SplitReplayBuffer(1000)
    fill(buffer, keep=100, change=0)
    batch = buffer.sample(64, np.random.default_rng(0))
    assert len(batch.action) == 64 and set(batch.action.tolist()) == {0}
    fill(buffer, keep=0, change=10)
    assert buffer.split_sizes(64) == (54, 10)
    only_change = SplitReplayBuffer(10)
    fill(only_change, keep=0, change=3)
    assert only_change.split_sizes(64) == (0, 3)
    with pytest.raises(ValueError):
        SplitReplayBuffer(10).sample(4, np.random.default_rng(0))


def test_ring_overwrites_the_oldest() -> None:
    buffer = SplitReplayBuffer(5)
    fill(buffer, keep=8, change=0)
    assert buffer.keep.size == 5
    assert sorted(buffer.keep.reward.tolist()) == [3.0, 4.0, 5.0, 6.0, 7.0]


def test_save_load_round_trip(tmp_path: Path) -> None:
    buffer = SplitReplayBuffer(20)
    fill(buffer, keep=25, change=6)
    path = tmp_path / "replay.npz"
    with open(path, "wb") as handle:
        buffer.save_to(handle)
    loaded = SplitReplayBuffer.load(path)
    for name in ("keep", "change"):
        a, b = getattr(buffer, name), getattr(loaded, name)
        assert (a.position, a.size, a.capacity) == (b.position, b.size, b.capacity)
        for field in ("grid", "vector", "action", "reward", "next_grid", "next_vector", "done"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    one = buffer.sample(16, np.random.default_rng(3))
    two = loaded.sample(16, np.random.default_rng(3))
    np.testing.assert_array_equal(one.grid, two.grid)
