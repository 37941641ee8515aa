"""The greedy inference policy over a trained Q-network: `act(scene) -> Action`.

Whether the safety check applies is the controller's business, not the policy's: `dqn` and
`rule-based-dqn` are the same policy under a controller without or with the check.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from agent import model_io
from agent.network import QNetwork
from agent.state import COLUMNS, ROWS, STATES, encode
from planner.actions import Action
from planner.observer import Publisher, Snapshot
from planner.scene import Scene


class DQNPolicy:
    """argmax_a Q(state(scene), a); keeps the lane if the network outputs non-finite values.

    `observers` (planner.observer) get a "q" snapshot per decision: the Q-values, the action
    and the 45x3 grid as the network saw it; built only while somebody subscribes.
    """

    def __init__(self, network: QNetwork) -> None:
        self.network = network.eval()
        self.observers = Publisher()
        sizes = {size: name for name, size in STATES.items()}
        self.state = sizes[network.vector_size]  # the state variant the network was trained on

    @classmethod
    def from_file(cls, path: Path | None = None) -> DQNPolicy:
        """Load a verified model; the shipped one when `path` is None."""
        return cls(model_io.load(path))

    def _q(self, obs: dict[str, np.ndarray]) -> torch.Tensor:
        with torch.no_grad():
            return self.network(
                torch.from_numpy(obs["grid"]).unsqueeze(0),
                torch.from_numpy(obs["vector"]).unsqueeze(0),
            )[0]

    def q_values(self, scene: Scene) -> torch.Tensor:
        return self._q(encode(scene, self.state))

    def act(self, scene: Scene) -> Action:
        obs = encode(scene, self.state)
        q = self._q(obs)
        action = Action(int(torch.argmax(q).item())) if bool(torch.isfinite(q).all()) else None
        self.observers.publish("q", lambda: _q_snapshot(q, obs, action))
        return Action.KEEP if action is None else action


def _q_snapshot(q: torch.Tensor, obs: dict[str, np.ndarray], action: Action | None) -> Snapshot:
    values = [float(v) for v in q.tolist()]
    return {
        "q": [round(v, 4) if math.isfinite(v) else None for v in values],
        "action": "KEEP" if action is None else action.name,
        "finite": action is not None,
        "grid": np.round(obs["grid"].reshape(ROWS, COLUMNS), 3).tolist(),  # 60 m ahead first
    }
