"""A Stable-Baselines3 model as a planner policy: `act(scene) -> Action`.

The model must have been trained on `agent.env.LaneChangeEnv` (or anything with the same
observation space): its Dict observation space says which state variant (paper or lookahead)
to encode. SB3 is an optional dependency, imported only here and only when such a policy is
asked for.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agent.state import GRID_SHAPE, STATES, encode
from planner.actions import Action
from planner.scene import Scene


class SB3PolicyError(ValueError):
    """A model file that cannot drive (missing, not SB3, another observation space)."""


class SB3Policy:
    """Greedy (deterministic) actions of a loaded SB3 model."""

    def __init__(self, model: Any) -> None:
        space = model.observation_space
        try:
            grid_shape = tuple(space["grid"].shape)
            size = int(space["vector"].shape[0])
        except (KeyError, TypeError, IndexError) as error:
            raise SB3PolicyError(
                "the SB3 model's observations are not LaneChangeEnv's {grid, vector}"
            ) from error
        sizes = {n: name for name, n in STATES.items()}
        if grid_shape != GRID_SHAPE or size not in sizes:
            raise SB3PolicyError(
                f"the SB3 model takes grid {grid_shape} and vector ({size},); "
                f"LaneChangeEnv gives grid {GRID_SHAPE} and vector of {sorted(sizes)}"
            )
        self.model = model
        self.state = sizes[size]

    @classmethod
    def from_file(cls, path: Path) -> SB3Policy:
        if not path.is_file():
            raise SB3PolicyError(f"SB3 model file {path} not found")
        try:
            from stable_baselines3 import DQN
        except ModuleNotFoundError:
            raise SB3PolicyError(
                "sb3:PATH needs stable-baselines3: pip install 'lanechange[sb3]'"
            ) from None
        try:
            model = DQN.load(str(path), device="cpu")
        except Exception as error:  # SB3 raises many kinds for a bad zip
            message = str(error).splitlines()[0] if str(error) else type(error).__name__
            raise SB3PolicyError(f"cannot load SB3 model {path}: {message}") from None
        return cls(model)

    def act(self, scene: Scene) -> Action:
        obs = encode(scene, self.state)
        action, _ = self.model.predict(obs, deterministic=True)
        return Action(int(np.asarray(action).reshape(-1)[0]))
