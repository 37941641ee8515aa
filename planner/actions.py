"""The paper's three high-level actions and the Policy interface every decision maker meets."""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from planner.scene import Scene


class Action(IntEnum):
    """Table I of the paper: a0 keep lane, a1 change left, a2 change right."""

    KEEP = 0
    LEFT = 1
    RIGHT = 2


class Policy(Protocol):
    """Anything that maps a scene to an action. Policies see only the scene."""

    def act(self, scene: Scene) -> Action: ...
