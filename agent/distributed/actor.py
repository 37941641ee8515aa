"""An Ape-X rollout worker: one mock simulator plus controller (the training env) driven by a
recent copy of the Q-network at the worker's own exploration rate.

Plain Python, so it runs in-process in tests; `agent.distributed.apex` wraps it as a Ray actor.
`collect` drives at most `max_steps` decisions of the current lap and returns them as arrays;
the learner sends new weights between calls (a Ray actor runs its calls in order, so weights
pushed while a chunk is driven apply from the next chunk on).
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from agent.distributed.cluster import ShippedFile, materialise, quiet_worker
from agent.dqn import obs_tensors
from agent.env import EnvConfig, LaneChangeEnv
from agent.network import ACTIONS, QNetwork


def actor_epsilon(base: float, index: int, actors: int, alpha: float = 7.0) -> float:
    """Ape-X's spread of exploration rates, eps_i = base^(1 + alpha i / (N - 1)), applied to the
    paper's annealed epsilon (Eq. 8 at the learner's step count): actor 0 explores as the
    single-process run would, the last one nearly greedily."""
    if actors <= 1:
        return base
    return float(base ** (1.0 + alpha * index / (actors - 1)))


class RolloutWorker:
    """See the module docstring. `seed` and `index` give the worker its own random stream."""

    def __init__(self, env: EnvConfig, map_file: ShippedFile | None, index: int, seed: int) -> None:
        quiet_worker()
        if map_file is not None:
            env = replace(env, map_path=materialise(map_file))
        self.env = LaneChangeEnv(env)
        self.network = QNetwork().eval()
        self.device = torch.device("cpu")
        self.rng = np.random.default_rng([seed, index, os.getpid()])
        self.index = index
        self.weights_version = -1
        self._obs: dict[str, np.ndarray] | None = None
        self._lap_seed: int | None = None

    def set_weights(self, state: dict[str, torch.Tensor], version: int) -> int:
        self.network.load_state_dict(state)
        self.weights_version = version
        return version

    def _act(self, obs: dict[str, np.ndarray], epsilon: float) -> int:
        if self.rng.random() < epsilon:
            return int(self.rng.integers(0, ACTIONS))
        with torch.no_grad():
            q = self.network(*obs_tensors(obs, self.device))[0]
        if not bool(torch.isfinite(q).all()):
            return 0
        return int(torch.argmax(q).item())

    def collect(self, lap_seed: int, max_steps: int, epsilon: float) -> dict[str, Any]:
        """Up to `max_steps` decisions of lap `lap_seed` (started anew when it is not the lap in
        progress). Returns the transitions as stacked arrays, and "episode" (the env's summary)
        when the lap ended in this chunk."""
        if self._obs is None or lap_seed != self._lap_seed:
            self._obs, _ = self.env.reset(seed=lap_seed)
            self._lap_seed = lap_seed
        columns: dict[str, list[Any]] = {
            k: [] for k in ("grid", "vector", "action", "reward", "next_grid", "next_vector")
        }
        done: list[bool] = []
        summary = None
        obs = self._obs
        for _ in range(max_steps):
            action = self._act(obs, epsilon)
            next_obs, reward, terminated, truncated, info = self.env.step(action)
            columns["grid"].append(obs["grid"])
            columns["vector"].append(obs["vector"])
            columns["action"].append(action)
            columns["reward"].append(float(reward))
            columns["next_grid"].append(next_obs["grid"])
            columns["next_vector"].append(next_obs["vector"])
            done.append(bool(terminated))
            obs = next_obs
            if terminated or truncated:
                summary = info["episode"]
                break
        self._obs = None if summary is not None else obs
        chunk: dict[str, Any] = {k: np.asarray(v) for k, v in columns.items()}
        chunk["done"] = np.asarray(done)
        chunk["episode"] = summary
        chunk["weights_version"] = self.weights_version
        chunk["epsilon"] = epsilon
        return chunk

    def pid(self) -> int:
        return os.getpid()


def transitions(chunk: dict[str, Any]) -> list[tuple[dict[str, np.ndarray], int, float, Any, bool]]:
    """A chunk's transitions as (obs, action, reward, next_obs, done) for the replay buffer."""
    rows = []
    for i in range(len(chunk["action"])):
        obs = {"grid": chunk["grid"][i], "vector": chunk["vector"][i]}
        next_obs = {"grid": chunk["next_grid"][i], "vector": chunk["next_vector"][i]}
        rows.append(
            (
                obs,
                int(chunk["action"][i]),
                float(chunk["reward"][i]),
                next_obs,
                bool(chunk["done"][i]),
            )
        )
    return rows
