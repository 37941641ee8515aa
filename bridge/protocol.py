"""The sans-I/O protocol session: one per websocket connection, text frames in, frames out.

`BridgeSession.receive_text(text)` returns the frames to send back, in order, and performs no
I/O. Invariants (PROTOCOL.md §1.3, §2; RELIABILITY.md §4):
- never raises, whatever the text;
- every frame starting with `42` gets exactly one reply: `42["control",...]` for valid data
  telemetry with a valid control, otherwise `42["manual",{}]`; `2` gets `3`; anything else gets
  nothing. It never sends `0{...}`, `40` or an unsolicited frame, and never asks to close;
- problems are counted by reason in `counters` and logged once per kind, in one line.

One refinement of "answer manual on failure": before the first control of a connection, a
controller failure is answered with an *empty* control instead. Manual at that point would lock
the simulator into an endless null/manual exchange (PROTOCOL.md §2, point 1), while an empty path
keeps the parked car where it is and brings the next data frame, so the controller gets another
try. A map mismatch is always answered manual: the car must not drive on the wrong map.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from bridge.frames import (
    MANUAL_FRAME,
    PONG_FRAME,
    ControlRejected,
    DataTelemetry,
    Ignored,
    Invalid,
    NullTelemetry,
    Ping,
    decode_frame,
    encode_control,
)
from bridge.reasonlog import ReasonLog, excerpt
from planner.controller import Controller
from planner.errors import MapMismatchError
from planner.messages import Control

logger = logging.getLogger("bridge")

EMPTY_CONTROL_FRAME = '42["control",{"next_x":[],"next_y":[]}]'
LOCALE_HINT = (
    "telemetry looks locale-corrupted (decimal commas in numbers): start the simulator with "
    "LC_ALL=C or LANG=en_US.UTF-8 (on Windows: Region > Format 'English (United States)')"
)


@dataclass
class SessionCounters:
    """What one session has seen and sent. `add` merges another session's counts."""

    frames_received: int = 0
    frames_answered: int = 0  # replies to `42` frames: controls_sent + manuals_sent
    controls_sent: int = 0
    manuals_sent: int = 0
    data_frames: int = 0
    null_frames: int = 0
    pings: int = 0
    ignored_frames: int = 0
    binary_frames: int = 0
    empty_controls: int = 0
    invalid_frames: Counter[str] = field(default_factory=Counter)
    controller_errors: Counter[str] = field(default_factory=Counter)
    rejected_controls: Counter[str] = field(default_factory=Counter)
    last_data_work_ms: float | None = None  # decode + controller + encode of the last data frame

    def add(self, other: SessionCounters) -> None:
        for name in _INT_FIELDS:
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.invalid_frames.update(other.invalid_frames)
        self.controller_errors.update(other.controller_errors)
        self.rejected_controls.update(other.rejected_controls)
        if other.last_data_work_ms is not None:
            self.last_data_work_ms = other.last_data_work_ms

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {name: getattr(self, name) for name in _INT_FIELDS}
        out["invalid_frames"] = sum(self.invalid_frames.values())
        out["invalid_by_reason"] = dict(sorted(self.invalid_frames.items()))
        out["controller_errors"] = dict(sorted(self.controller_errors.items()))
        out["rejected_controls"] = dict(sorted(self.rejected_controls.items()))
        out["last_data_work_ms"] = self.last_data_work_ms
        return out


_INT_FIELDS = (
    "frames_received",
    "frames_answered",
    "controls_sent",
    "manuals_sent",
    "data_frames",
    "null_frames",
    "pings",
    "ignored_frames",
    "binary_frames",
    "empty_controls",
)


class BridgeSession:
    """Protocol state of one connection; the controller is this connection's own."""

    def __init__(
        self,
        controller: Controller,
        *,
        reason_log: ReasonLog | None = None,
        max_frame_chars: int = 1 << 20,
    ) -> None:
        self.controller = controller
        self.counters = SessionCounters()
        self._log = reason_log or ReasonLog(logger)
        self._max_frame_chars = max_frame_chars
        self._control_sent = False

    # -- public API -----------------------------------------------------------------------

    def receive_text(self, text: str) -> list[str]:
        """Frames to send back for one incoming text frame (never raises)."""
        try:
            return self._receive(text)
        except Exception as error:  # a bug must not kill the connection or stall the loop
            self._log.warn(
                f"internal:{type(error).__name__}",
                f"internal error on a frame ({type(error).__name__}: "
                f"{excerpt(str(error))}); answered manual",
                logging.ERROR,
            )
            is_42 = isinstance(text, str) and text.lstrip(" \t\r\n\ufeff").startswith("42")
            return [self._manual()] if is_42 else []

    def receive_bytes(self, data: bytes) -> list[str]:
        """Binary frames are not part of the protocol: ignored (RELIABILITY.md F01)."""
        self.counters.frames_received += 1
        self.counters.binary_frames += 1
        self._log.warn("binary", f"ignored a binary frame of {len(data)} bytes: {excerpt(data)}")
        return []

    # -- internals ------------------------------------------------------------------------

    def _manual(self) -> str:
        self.counters.manuals_sent += 1
        self.counters.frames_answered += 1
        return MANUAL_FRAME

    def _receive(self, text: str) -> list[str]:
        started = time.perf_counter()
        self.counters.frames_received += 1
        decoded = decode_frame(text, self._max_frame_chars)
        if isinstance(decoded, NullTelemetry):
            self.counters.null_frames += 1
            return [self._manual()]
        if isinstance(decoded, DataTelemetry):
            self.counters.data_frames += 1
            reply = self._drive(decoded)
            self.counters.last_data_work_ms = (time.perf_counter() - started) * 1e3
            return [reply]
        if isinstance(decoded, Ping):
            self.counters.pings += 1
            return [PONG_FRAME]
        if isinstance(decoded, Invalid):
            self.counters.invalid_frames[decoded.reason] += 1
            self._log.warn(
                f"invalid:{decoded.reason}",
                f"rejected a 42 frame ({decoded.reason}), answered manual: {excerpt(text)}",
            )
            if decoded.locale_suspect:
                self._log.warn("locale", f"{LOCALE_HINT}", logging.ERROR)
            return [self._manual()]
        assert isinstance(decoded, Ignored)
        self.counters.ignored_frames += 1
        if logger.isEnabledFor(logging.DEBUG):
            logger.debug("ignored frame (%s): %s", decoded.reason, excerpt(text))
        return []

    def _drive(self, decoded: DataTelemetry) -> str:
        try:
            control: Control = self.controller.on_telemetry(decoded.telemetry)
        except MapMismatchError as error:
            self.counters.controller_errors["map_mismatch"] += 1
            self._log.warn(
                "map_mismatch",
                "the simulator's positions do not fit the loaded map "
                f"({excerpt(str(error))}); pass --map PATH with your highway_map.csv. "
                "Not driving (answering manual).",
                logging.ERROR,
            )
            return self._manual()
        except Exception as error:
            kind = type(error).__name__
            self.counters.controller_errors[kind] += 1
            self._log.warn(
                f"controller:{kind}",
                f"the controller failed ({kind}: {excerpt(str(error))}); "
                f"answered {self._fallback_name()}",
                logging.ERROR,
            )
            return self._fallback()
        try:
            frame = encode_control(control)
        except ControlRejected as error:
            self.counters.rejected_controls[error.reason] += 1
            self._log.warn(
                f"control:{error.reason}",
                f"the controller's path was unusable ({error.reason}); "
                f"answered {self._fallback_name()}",
                logging.ERROR,
            )
            return self._fallback()
        if frame == EMPTY_CONTROL_FRAME:
            self.counters.empty_controls += 1
            self._log.warn("empty_control", "replied with 0 points: the car will not move")
        return self._control(frame)

    def _control(self, frame: str) -> str:
        self._control_sent = True
        self.counters.controls_sent += 1
        self.counters.frames_answered += 1
        return frame

    def _fallback_name(self) -> str:
        return "manual" if self._control_sent else "an empty control (first frame)"

    def _fallback(self) -> str:
        if self._control_sent:
            return self._manual()
        self.counters.empty_controls += 1
        return self._control(EMPTY_CONTROL_FRAME)
