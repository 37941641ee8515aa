"""Decision makers that need no learning: keep-lane, the paper's rule-based baseline, random.

Each maps a Scene to an Action (planner.actions.Policy). The controller handles legality
(a left from lane 0 is illegal and the car stays) and, when enabled, the safety check.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.actions import Action
from planner.scene import Scene

RULE_BASED_TRIGGER_M = 20.0  # the paper: change when the car ahead is closer than 20 m


class KeepLanePolicy:
    """Never changes lanes."""

    def act(self, scene: Scene) -> Action:
        return Action.KEEP


@dataclass
class RuleBasedPolicy:
    """The paper's baseline (section IV-C): when the car ahead in the ego's lane is closer than
    20 m, change to a neighbour lane whose car ahead is further away (or absent); prefer left."""

    trigger_m: float = RULE_BASED_TRIGGER_M

    def act(self, scene: Scene) -> Action:
        own = scene.leader(scene.ego_lane)
        if own is None or own.gap_m >= self.trigger_m:
            return Action.KEEP
        for action, lane in ((Action.LEFT, scene.ego_lane - 1), (Action.RIGHT, scene.ego_lane + 1)):
            if not scene.has_lane(lane):
                continue
            other = scene.leader(lane)
            if other is None or other.gap_m > own.gap_m:
                return action
        return Action.KEEP


@dataclass
class RandomPolicy:
    """Uniform over the three actions, from its own seeded generator."""

    seed: int = 0
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def act(self, scene: Scene) -> Action:
        return Action(int(self.rng.integers(0, 3)))


@dataclass
class AdversarialPolicy:
    """A test opponent for the safety check: at every decision it asks for the lane change that
    brings the ego closest to another car (the neighbour lane holding the car nearest to the
    ego along the road, alongside counting as nearest); with no car in a neighbour lane, any
    legal change. It never asks to keep the lane."""

    def act(self, scene: Scene) -> Action:
        best: tuple[float, Action] | None = None
        for action, lane in ((Action.LEFT, scene.ego_lane - 1), (Action.RIGHT, scene.ego_lane + 1)):
            if not scene.has_lane(lane):
                continue
            nearest = min((abs(c.gap_m) for c in scene.cars if c.lane == lane), default=1e9)
            if best is None or nearest < best[0]:
                best = (nearest, action)
        assert best is not None  # every lane has at least one neighbour
        return best[1]
