"""Helpers of the bridge tests: a fixed controller (so tests see the bridge, not a planner)."""

from __future__ import annotations

from collections.abc import Callable

from planner.messages import Control, Telemetry

FIXED_CONTROL = Control(next_x=(909.9, 910.3, 910.7), next_y=(1128.67, 1128.67, 1128.67))
FIXED_CONTROL_FRAME = (
    '42["control",{"next_x":[909.9,910.3,910.7],"next_y":[1128.67,1128.67,1128.67]}]'
)
MANUAL = '42["manual",{}]'


class FixedController:
    """Answers every telemetry with FIXED_CONTROL and remembers what it was given."""

    def __init__(self) -> None:
        self.seen: list[Telemetry] = []

    def on_telemetry(self, telemetry: Telemetry) -> Control:
        self.seen.append(telemetry)
        return FIXED_CONTROL


class ScriptedController:
    """Calls `behaviour(telemetry)` for each frame: return a Control or raise."""

    def __init__(self, behaviour: Callable[[Telemetry], Control]) -> None:
        self.behaviour = behaviour

    def on_telemetry(self, telemetry: Telemetry) -> Control:
        return self.behaviour(telemetry)
