"""The Controller interface the bridge and the training env call once per telemetry frame."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from planner.messages import Control, Telemetry


class Controller(Protocol):
    """Per-connection state machine: one validated telemetry frame in, one control out."""

    def on_telemetry(self, telemetry: Telemetry) -> Control: ...


ControllerFactory = Callable[[], Controller]
