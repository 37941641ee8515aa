"""The simulator's text frames: decode one incoming frame, encode the two frames we answer with.

Pure functions, no I/O, no state. Invariants:
- `decode_frame` never raises for any `str`: every outcome is one of the `Decoded` variants.
  A frame whose text starts with `42` (after optional whitespace/BOM) always decodes to
  `NullTelemetry`, `DataTelemetry` or `Invalid`, so the session can answer it exactly once.
- `encode_control` returns a frame with JSON numbers only, all finite, equal lengths and at most
  `MAX_CONTROL_POINTS` points, or raises `ControlRejected`; it never emits NaN or strings.
Frame shapes are PROTOCOL.md §1.3 and §3; the bad-input kinds are RELIABILITY.md §4.

Both directions go through orjson, about four times faster than the standard library's json on
these frames (round ten: 14 -> 3.5 us to parse a frame, 24 -> 2 us to print a control). Its
answers are the standard library's, with these differences, all harmless here:
- parsing: whatever orjson refuses (NaN and Infinity literals, numbers beyond a double, lone
  surrogates, nesting beyond 1024, ...) is parsed again by `json.loads`, exactly as before, so
  the reasons are unchanged. Where it accepts, it differs on integers beyond 64 bits, which it
  gives as floats: every numeric field is bounded far below 2**63, so such a number is
  `implausible` either way (tests/bridge/test_frames_orjson.py checks the decoded outcome
  against the json-only reference over arbitrary frames). And it accepts nesting up to 1024
  levels, where `json.loads` gave up near Python's recursion limit less the caller's stack
  depth (`too_deep`): such a frame now gets the reason its shape earns, whatever the caller;
- printing: the same shortest digits as `repr`, but a magnitude below 1e-4 prints as
  `0.00001234` or `1.234e-5` where json prints `1.234e-05`: the same number for any JSON parser
  (the simulator's `float.Parse` included, PROTOCOL.md §3.3).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import orjson
from pydantic import ValidationError

from planner.messages import MAX_ABS_XY_M, MAX_CONTROL_POINTS, Control, Telemetry, validation_reason

MANUAL_FRAME = '42["manual",{}]'
PONG_FRAME = "3"
PING_FRAME = "2"
_LEADING_JUNK = " \t\r\n\ufeff"
# A value followed by ",<digit>" right after a key: `"x":909,48` is a decimal comma (PROTOCOL.md
# §3.5). Well-formed frames never match: after a key's number comes `,"` or `}`.
_DECIMAL_COMMA = re.compile(r'":-?\d+,\d')
# The model's own validator: `Telemetry.model_validate` without its Python wrapper (the same
# call with the same defaults, about 0.7 us a frame less).
_validate = Telemetry.__pydantic_validator__.validate_python


@dataclass(frozen=True, slots=True)
class Ping:
    """Engine.IO ping `2`: answered with `3`."""


@dataclass(frozen=True, slots=True)
class NullTelemetry:
    """`42["telemetry",null]`: no physics step since the last data frame; answered manual."""


@dataclass(frozen=True, slots=True)
class DataTelemetry:
    """A valid data telemetry frame."""

    telemetry: Telemetry


@dataclass(frozen=True, slots=True)
class Invalid:
    """A `42` frame we cannot use; answered manual. `reason` is short and stable (a counter key)."""

    reason: str
    locale_suspect: bool = False


@dataclass(frozen=True, slots=True)
class Ignored:
    """A frame that is not ours to answer (`3`, `40`, `41`, `1`, empty, ...)."""

    reason: str


Decoded = Ping | NullTelemetry | DataTelemetry | Invalid | Ignored


class ControlRejected(ValueError):
    """A controller's `Control` that must not reach the simulator; `reason` is a counter key."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class _NonFiniteLiteral(ValueError):
    pass


def _reject_constant(name: str) -> Any:
    # json.loads accepts NaN/Infinity/-Infinity by default (RELIABILITY.md F10).
    raise _NonFiniteLiteral(name)


def _parse_json(payload: str) -> tuple[Any, str | None]:
    """(value, None) or (None, reason): orjson, and what it refuses by `json.loads` (the
    module docstring says why the answers are the same)."""
    try:
        return orjson.loads(payload), None
    except orjson.JSONDecodeError:
        return _parse_json_stdlib(payload)


def _parse_json_stdlib(payload: str) -> tuple[Any, str | None]:
    """The standard library's answer, and the reason when it refuses."""
    try:
        return json.loads(payload, parse_constant=_reject_constant), None
    except _NonFiniteLiteral:
        return None, "non_finite_literal"
    except json.JSONDecodeError:
        return None, "bad_json"
    except RecursionError:  # deep nesting raises this, not ValueError (F13)
        return None, "too_deep"
    except ValueError:  # int with more than 4300 digits (F12)
        return None, "huge_number"


def _rows_look_locale_broken(data: dict[str, Any]) -> bool:
    # Under a decimal-comma locale each 7-number row splits into up to 14 numbers (F19, F24).
    rows = data.get("sensor_fusion")
    if not isinstance(rows, list):
        return False
    return any(isinstance(row, list) and 7 < len(row) <= 14 for row in rows[:20])


def decode_frame(text: str, max_chars: int = 1 << 20) -> Decoded:
    """Classify and validate one incoming text frame (never raises)."""
    frame = text.lstrip(_LEADING_JUNK) if text[:1] in _LEADING_JUNK else text
    if frame == PING_FRAME:
        return Ping()
    if not frame.startswith("42"):
        return Ignored(f"engineio:{frame[:2]!r}" if frame else "empty")
    if len(frame) > max_chars:
        return Invalid("too_large")
    payload = frame[2:]
    value, reason = _parse_json(payload)
    if reason is not None:
        suspect = reason == "bad_json" and _DECIMAL_COMMA.search(payload[:4096]) is not None
        return Invalid(reason, locale_suspect=suspect)
    if not isinstance(value, list) or not 1 <= len(value) <= 2:
        return Invalid("not_event_array")
    name = value[0]
    if not isinstance(name, str):
        return Invalid("event_name_not_string")
    if name != "telemetry":
        return Invalid("unknown_event")
    if len(value) == 1:
        return Invalid("no_payload")
    data = value[1]
    if data is None:
        return NullTelemetry()
    if not isinstance(data, dict):
        return Invalid("payload_not_object")
    try:
        telemetry = _validate(data)
    except ValidationError as error:
        return Invalid(validation_reason(error), locale_suspect=_rows_look_locale_broken(data))
    return DataTelemetry(telemetry)


def _numbers(values: Iterable[Any], name: str) -> list[float | int]:
    if not isinstance(values, list | tuple):
        if isinstance(values, str | bytes | dict) or not hasattr(values, "__iter__"):
            raise ControlRejected(f"wrong_type:{name}")
        values = values.tolist() if hasattr(values, "tolist") else list(values)
    out: list[float | int] = []
    for value in values:
        kind = type(value)
        if kind is not float and kind is not int:
            # bool is an int subclass but not a JSON number here; numpy scalars convert.
            if isinstance(value, bool) or not hasattr(value, "__float__"):
                raise ControlRejected(f"not_a_number:{name}")
            try:
                value = float(value)
            except (TypeError, ValueError, OverflowError):
                raise ControlRejected(f"not_a_number:{name}") from None
        if not -MAX_ABS_XY_M <= value <= MAX_ABS_XY_M:  # also False for NaN
            non_finite = isinstance(value, float) and not math.isfinite(value)
            raise ControlRejected(f"non_finite:{name}" if non_finite else f"implausible:{name}")
        out.append(value)
    return out


def encode_control(control: Control) -> str:
    """`42["control",{"next_x":[...],"next_y":[...]}]`, compact, or raise `ControlRejected`."""
    try:
        raw_x, raw_y = control.next_x, control.next_y
    except AttributeError:
        raise ControlRejected("not_a_control") from None
    xs = _numbers(raw_x, "next_x")
    ys = _numbers(raw_y, "next_y")
    if len(xs) != len(ys):
        raise ControlRejected("length_mismatch")
    if len(xs) > MAX_CONTROL_POINTS:
        raise ControlRejected("too_many_points")
    # Compact, like json.dumps with separators=(",", ":"); every value is finite (checked above).
    body = orjson.dumps({"next_x": xs, "next_y": ys}).decode()
    return f'42["control",{body}]'
