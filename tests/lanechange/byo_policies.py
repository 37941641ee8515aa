"""Policies from "outside" for the --policy package.module:Name tests."""

from __future__ import annotations

from planner.actions import Action
from planner.scene import Scene


class AlwaysLeft:
    """Asks for a left change at every decision: the safety check must still have its say."""

    def __init__(self) -> None:
        self.calls = 0

    def act(self, scene: Scene) -> Action:
        self.calls += 1
        return Action.LEFT


class NoAct:
    """A class that is not a policy."""

    def decide(self, scene: Scene) -> Action:
        return Action.KEEP


class NeedsArguments:
    def __init__(self, threshold_m: float) -> None:
        self.threshold_m = threshold_m

    def act(self, scene: Scene) -> Action:
        return Action.KEEP


keep_instance = AlwaysLeft()
