"""The greedy inference policy over a trained Q-network: `act(scene) -> Action`.

Whether the safety check applies is the controller's business, not the policy's: `dqn` and
`rule-based-dqn` are the same policy under a controller without or with the check.
"""

from __future__ import annotations

from pathlib import Path

import torch

from agent import model_io
from agent.network import QNetwork
from agent.state import STATES, encode
from planner.actions import Action
from planner.scene import Scene


class DQNPolicy:
    """argmax_a Q(state(scene), a); keeps the lane if the network outputs non-finite values."""

    def __init__(self, network: QNetwork) -> None:
        self.network = network.eval()
        sizes = {size: name for name, size in STATES.items()}
        self.state = sizes[network.vector_size]  # the state variant the network was trained on

    @classmethod
    def from_file(cls, path: Path | None = None) -> DQNPolicy:
        """Load a verified model; the shipped one when `path` is None."""
        return cls(model_io.load(path))

    def q_values(self, scene: Scene) -> torch.Tensor:
        obs = encode(scene, self.state)
        with torch.no_grad():
            return self.network(
                torch.from_numpy(obs["grid"]).unsqueeze(0),
                torch.from_numpy(obs["vector"]).unsqueeze(0),
            )[0]

    def act(self, scene: Scene) -> Action:
        q = self.q_values(scene)
        if not bool(torch.isfinite(q).all()):
            return Action.KEEP
        return Action(int(torch.argmax(q).item()))
