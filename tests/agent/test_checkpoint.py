"""Checkpoints: full round trip, and a SIGKILL during a save leaves the last one loadable."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from agent import checkpoint
from agent.dqn import DQN, DQNConfig
from agent.replay import SplitReplayBuffer
from tests.agent.test_dqn import batch
from tests.agent.test_replay import fill


def trained() -> tuple[DQN, SplitReplayBuffer, np.random.Generator]:
    dqn = DQN(DQNConfig(target_sync_steps=2), seed=3)
    for _ in range(3):
        dqn.update(batch())
        dqn.on_step()
    replay = SplitReplayBuffer(50)
    fill(replay, keep=12, change=5)
    rng = np.random.default_rng(11)
    rng.random(7)
    return dqn, replay, rng


def test_round_trip_restores_everything(tmp_path: Path) -> None:
    dqn, replay, rng = trained()
    checkpoint.save(tmp_path, "ep-000001", dqn, replay, rng, {"episode": 1})
    folder = checkpoint.latest(tmp_path)
    assert folder == tmp_path / "ep-000001"
    loaded, loaded_replay, state = checkpoint.load(folder)
    assert state["trainer"] == {"episode": 1}
    assert loaded.counters() == dqn.counters()
    assert loaded.config == dqn.config
    for a, b in ((dqn.online, loaded.online), (dqn.target, loaded.target)):
        for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True):
            assert torch.equal(x, y)
    assert checkpoint.restore_rng(state).random() == rng.random()
    assert len(loaded_replay) == len(replay)
    # The optimizer state came back too: one more identical update gives identical weights.
    dqn.update(batch(seed=5))
    loaded.update(batch(seed=5))
    for x, y in zip(dqn.online.parameters(), loaded.online.parameters(), strict=True):
        assert torch.equal(x, y)


def test_newer_save_replaces_and_prunes(tmp_path: Path) -> None:
    dqn, replay, rng = trained()
    for episode in range(1, 5):
        checkpoint.save(tmp_path, f"ep-{episode:06d}", dqn, replay, rng, {"episode": episode})
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == ["ep-000003", "ep-000004"]
    assert checkpoint.latest(tmp_path) == tmp_path / "ep-000004"
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.save(tmp_path, "ep-000004", dqn, replay, rng, {})


def test_tampered_checkpoint_is_refused(tmp_path: Path) -> None:
    dqn, replay, rng = trained()
    folder = checkpoint.save(tmp_path, "ep-000001", dqn, replay, rng, {})
    with open(folder / checkpoint.REPLAY, "r+b") as handle:
        handle.seek(100)
        handle.write(b"\x00\x01\x02")
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.load(folder)


SAVER = """
import sys
from pathlib import Path
import numpy as np
from agent import checkpoint
from agent.dqn import DQN
from agent.replay import SplitReplayBuffer
from tests.agent.test_replay import fill
root = Path(sys.argv[1])
dqn = DQN()
replay = SplitReplayBuffer(3000)
fill(replay, keep=2500, change=500)
rng = np.random.default_rng(0)
episode = 0
while True:
    episode += 1
    dqn.steps = episode
    checkpoint.save(root, f"ep-{episode:06d}", dqn, replay, rng, {"episode": episode})
    print(episode, flush=True)
"""


@pytest.mark.slow
def test_sigkill_during_save_leaves_the_last_checkpoint_loadable(tmp_path: Path) -> None:
    root = tmp_path / "ckpt"
    rng = np.random.default_rng(1)
    repo = Path(__file__).resolve().parents[2]
    for trial in range(5):
        proc = subprocess.Popen(
            [sys.executable, "-c", SAVER, str(root)],
            cwd=repo,
            stdout=subprocess.PIPE,
            env={**os.environ, "PYTHONPATH": str(repo)},
        )
        assert proc.stdout is not None
        proc.stdout.readline()  # at least one save completed (or one from a previous trial)
        time.sleep(float(rng.uniform(0.0, 0.3)))  # land anywhere inside a later save
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        checkpoint.clean_stale(root)
        assert not list(root.rglob("*.tmp"))
        folder = checkpoint.latest(root)
        assert folder is not None, f"trial {trial}: no latest checkpoint"
        dqn, replay, state = checkpoint.load(folder)
        assert dqn.steps == state["trainer"]["episode"]
        assert len(replay) == 3000
        assert json.loads((root / checkpoint.LATEST).read_text())["checkpoint"] == folder.name
