"""The paper's split experience pool (Sec. IV-B.2): keep-lane and lane-change experiences live
in two ring buffers, and each batch takes half its samples from each.

Which side an experience goes to is decided by the action the agent chose (keep vs left/right),
not by what the controller then did. When one side has fewer samples than its half, the other
side fills the rest, so a batch always has `batch_size` samples once `len(self) >= batch_size`.
The buffers are plain numpy arrays, saved and loaded as .npz (no pickle).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from agent.state import GRID_SHAPE, VECTOR_SIZE

FIELDS = ("grid", "vector", "action", "reward", "next_grid", "next_vector", "done")


@dataclass(frozen=True, slots=True)
class Batch:
    grid: np.ndarray  # (B, 135) float32: the 45x3 grid, row-major
    vector: np.ndarray  # (B, 3) float32
    action: np.ndarray  # (B,) int64
    reward: np.ndarray  # (B,) float32
    next_grid: np.ndarray
    next_vector: np.ndarray
    done: np.ndarray  # (B,) float32: 1 where the episode terminated (no bootstrap)


class RingBuffer:
    """Fixed-capacity FIFO of transitions."""

    def __init__(self, capacity: int, vector_size: int = VECTOR_SIZE) -> None:
        if capacity < 1:
            raise ValueError("replay capacity must be at least 1")
        self.capacity = capacity
        self.grid = np.zeros((capacity, *GRID_SHAPE), dtype=np.float32)
        self.vector = np.zeros((capacity, vector_size), dtype=np.float32)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.next_grid = np.zeros((capacity, *GRID_SHAPE), dtype=np.float32)
        self.next_vector = np.zeros((capacity, vector_size), dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)
        self.position = 0
        self.size = 0

    def add(
        self,
        obs: dict[str, np.ndarray],
        action: int,
        reward: float,
        next_obs: dict[str, np.ndarray],
        done: bool,
    ) -> None:
        i = self.position
        self.grid[i] = obs["grid"]
        self.vector[i] = obs["vector"]
        self.action[i] = action
        self.reward[i] = reward
        self.next_grid[i] = next_obs["grid"]
        self.next_vector[i] = next_obs["vector"]
        self.done[i] = float(done)
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def take(self, indices: np.ndarray) -> list[np.ndarray]:
        return [getattr(self, name)[indices] for name in FIELDS]


class SplitReplayBuffer:
    """Keep-lane and lane-change ring buffers; batches half from each."""

    def __init__(self, capacity_per_side: int = 50_000, vector_size: int = VECTOR_SIZE) -> None:
        self.keep = RingBuffer(capacity_per_side, vector_size)
        self.change = RingBuffer(capacity_per_side, vector_size)

    def __len__(self) -> int:
        return self.keep.size + self.change.size

    def add(
        self,
        obs: dict[str, np.ndarray],
        action: int,
        reward: float,
        next_obs: dict[str, np.ndarray],
        done: bool,
    ) -> None:
        side = self.keep if action == 0 else self.change
        side.add(obs, action, reward, next_obs, done)

    def split_sizes(self, batch_size: int) -> tuple[int, int]:
        """How many samples come from (keep, change): half each, the fuller side topping up."""
        keep_n = min(batch_size // 2, self.keep.size)
        change_n = min(batch_size - keep_n, self.change.size)
        keep_n = min(batch_size - change_n, self.keep.size)
        return keep_n, change_n

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        if len(self) == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        keep_n, change_n = self.split_sizes(batch_size)
        parts = []
        for side, n in ((self.keep, keep_n), (self.change, change_n)):
            if n:
                parts.append(side.take(rng.integers(0, side.size, size=n)))
        columns = [np.concatenate(col) for col in zip(*parts, strict=True)]
        return Batch(*columns)

    def save_to(self, handle: IO[bytes]) -> None:
        """Write both sides to an open binary file as .npz (only the filled rows)."""
        arrays: dict[str, np.ndarray] = {}
        for name, side in (("keep", self.keep), ("change", self.change)):
            arrays[f"{name}.meta"] = np.array(
                [side.capacity, side.position, side.size], dtype=np.int64
            )
            for field in FIELDS:
                arrays[f"{name}.{field}"] = getattr(side, field)[: side.size]
        np.savez(handle, **arrays)

    @classmethod
    def load(cls, path: Path) -> SplitReplayBuffer:
        with np.load(path, allow_pickle=False) as data:
            keep_meta = data["keep.meta"]
            buffer = cls(int(keep_meta[0]), int(data["keep.vector"].shape[1]))
            for name, side in (("keep", buffer.keep), ("change", buffer.change)):
                capacity, position, size = (int(v) for v in data[f"{name}.meta"])
                if capacity != side.capacity:
                    raise ValueError("replay sides have different capacities")
                for field in FIELDS:
                    stored = data[f"{name}.{field}"]
                    if field.endswith("grid") and stored.ndim > 2:  # before the flat grid
                        stored = stored.reshape(len(stored), -1)
                    getattr(side, field)[:size] = stored
                side.position, side.size = position, size
        return buffer


class NStepAccumulator:
    """Turns 1-step transitions into n-step ones before they reach the replay.

    Emits (s_t, a_t, r_t + gamma r_(t+1) + ... + gamma^(n-1) r_(t+n-1), s_(t+n), done) once n
    steps are pending; at a terminal step it flushes every pending transition with its shorter
    sum and done=True (no bootstrap, so the shorter horizon needs no other discount). At a
    truncation the pending ones are dropped: their bootstrap would need gamma^k with k < n,
    which the replay does not store. With n = 1 it passes transitions straight through.
    """

    def __init__(self, n: int, gamma: float) -> None:
        if n < 1:
            raise ValueError("n_step must be at least 1")
        self.n = n
        self.gamma = gamma
        self._pending: list[tuple[dict[str, np.ndarray], int, float]] = []

    def add(
        self,
        obs: dict[str, np.ndarray],
        action: int,
        reward: float,
        next_obs: dict[str, np.ndarray],
        terminated: bool,
        truncated: bool = False,
    ) -> list[tuple[dict[str, np.ndarray], int, float, dict[str, np.ndarray], bool]]:
        """Add one step; returns the n-step transitions now complete."""
        self._pending.append((obs, action, reward))
        out = []
        if terminated:
            while self._pending:
                out.append(self._pop(next_obs, True))
        elif len(self._pending) >= self.n:
            out.append(self._pop(next_obs, False))
        if truncated:
            self._pending.clear()
        return out

    def clear(self) -> None:
        """Drop the pending steps (an episode cut short: their bootstrap state is gone)."""
        self._pending.clear()

    def _pop(
        self, next_obs: dict[str, np.ndarray], done: bool
    ) -> tuple[dict[str, np.ndarray], int, float, dict[str, np.ndarray], bool]:
        total = sum(self.gamma**k * r for k, (_, _, r) in enumerate(self._pending))
        obs, action, _ = self._pending.pop(0)
        return obs, action, float(total), next_obs, done
