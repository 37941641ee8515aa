"""The simulator's side of the wire format (PROTOCOL.md §1.3, §3): its JSON printer and how it
reads what a server sends.

Invariant: `encode_telemetry` prints exactly what JSONObject.Print would: fixed key order, no
spaces, every number a float32 printed like C# float.ToString() ("G", 7 significant digits),
NaN/Infinity as strings. `parse_server_message` classifies a server text frame into what the
simulator does with it, with a one-line reason for every silent stall or dropped connection.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

TELEMETRY_KEYS = (
    "x",
    "y",
    "yaw",
    "speed",
    "s",
    "d",
    "previous_path_x",
    "previous_path_y",
    "end_path_s",
    "end_path_d",
    "sensor_fusion",
)
NULL_TELEMETRY = '42["telemetry",null]'
PING = "2"
PONG = "3"
FRAGMENT_BYTES = 1016  # websocket-sharp's WebSocket.FragmentLength


def format_float(value: float) -> str:
    """C# float.ToString() of float32(value): G format with 7 significant digits."""
    v = float(np.float32(value))
    if math.isnan(v):
        return '"NaN"'
    if math.isinf(v):
        # JSONObject tests IsInfinity first, so -inf is printed as "INFINITY" too (RELIABILITY C11).
        return '"INFINITY"'
    if v == 0.0:
        return "0"  # Mono prints -0 as 0
    return f"{v:.7G}"


def format_floats(values: Sequence[float] | np.ndarray) -> str:
    """A JSON array of float32 numbers, no spaces."""
    return "[" + ",".join(format_float(v) for v in np.asarray(values, dtype=np.float32)) + "]"


def round_like_wire(value: float) -> float | int:
    """What a JSON decoder gets for this number after the simulator printed it."""
    text = format_float(value)
    if text.startswith('"'):
        return float("nan") if text == '"NaN"' else float("inf")
    return int(text) if text.lstrip("-").isdigit() else float(text)


# 10^k for k = 0..13, exact in float64 (built from ints, so no pow() rounding is involved), and
# the thresholds 10^-6 .. 10^6 that pick k for a magnitude.
_POW10 = np.array([float(10**k) for k in range(14)])
_DECADES = np.array([10.0**e for e in range(-6, 7)])


def wire_numbers(values: Sequence[float] | np.ndarray) -> list[float | str]:
    """What a JSON decoder gets for each number after the simulator printed it, as floats.

    Equal, bit for bit, to `float(json.loads(format_float(v)))` (integral numbers as floats,
    -0 as 0.0); NaN and infinities stay the wire's strings ("NaN", "INFINITY"). Vectorised for
    1e-6 <= |v| < 1e7, where every step is exact: a float32 times 10^k (k <= 12) fits float64's
    53 bits, np.round ties to even like the printer, and one correctly rounded division gives
    the float the decoder would parse. Other magnitudes go through the printer itself.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        v = np.asarray(values, dtype=np.float32).astype(np.float64)
        a = np.abs(v)
        # k = 6 - (decimal exponent); a guess that is one off next to a power of ten (or any
        # magnitude outside the range) leaves the 7 digits m outside [1e6, 1e7): not `ok`.
        k = 13 - np.searchsorted(_DECADES, a, side="right")
        m = a * _POW10[k]
        ok = ((m >= 1e6) & (m < 1e7) & (k < 13)) | (a == 0.0)
        # + 0.0 turns -0.0 into 0.0, as the printer does.
        out = np.copysign(np.round(m) / _POW10[k], v) + 0.0
    result: list[float | str] = out.tolist()
    if not ok.all():
        for i in np.flatnonzero(~ok).tolist():
            decoded = round_like_wire(float(v[i]))
            if math.isnan(decoded):
                result[i] = "NaN"
            elif math.isinf(decoded):
                result[i] = "INFINITY"
            else:
                result[i] = float(decoded)
    return result


def parse_control_float(value: float) -> np.float32:
    """float.Parse(x.ToString()) of a JSON number as the simulator stores it (float32, 7 digits)."""
    return np.float32(float(format_float(value)))


def parse_control_floats(values: Sequence[float]) -> np.ndarray:
    """Vectorised parse_control_float: float32, rounded to 7 significant digits, float32 again.
    Exact for |v| < 1e7 (v * 10^k is exact in float64 for float32 v and k <= 12)."""
    v = np.array(values, dtype=np.float32).astype(np.float64)
    if v.size:
        a = np.abs(v)
        if a.min() > 0.0 and a.max() < 1e6:
            # The usual case (map coordinates): every exponent is finite and <= 5, so the general
            # formula below reduces to this, with the same float operations.
            scale = 10.0 ** (6.0 - np.floor(np.log10(a)))
            return (np.round(v * scale) / scale).astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        exponent = np.floor(np.log10(np.abs(v)))
    exponent = np.where(np.isfinite(exponent), exponent, 0.0)
    small = exponent <= 6.0
    scale = np.where(small, 10.0 ** (6.0 - np.minimum(exponent, 6.0)), 1.0)
    unscale = np.where(small, 1.0, 10.0 ** (np.maximum(exponent, 6.0) - 6.0))
    rounded = np.round(v * scale / unscale) * unscale / scale
    return rounded.astype(np.float32)


def encode_telemetry(
    x: float,
    y: float,
    yaw_deg: float,
    speed_mph: float,
    s: float,
    d: float,
    path_x: np.ndarray,
    path_y: np.ndarray,
    end_path_s: float,
    end_path_d: float,
    sensor_fusion: np.ndarray,
    ids: np.ndarray | None = None,
) -> str:
    """The data telemetry frame `42["telemetry",{...}]` (sensor_fusion rows: id x y vx vy s d)."""
    f = format_float
    rows = []
    count = sensor_fusion.shape[0]
    id_list = range(count) if ids is None else [int(i) for i in ids]
    for car_id, row in zip(id_list, sensor_fusion, strict=True):
        rows.append(f"[{car_id}," + ",".join(f(v) for v in row) + "]")
    return (
        f'42["telemetry",{{"x":{f(x)},"y":{f(y)},"yaw":{f(yaw_deg)},"speed":{f(speed_mph)},'
        f'"s":{f(s)},"d":{f(d)},"previous_path_x":{format_floats(path_x)},'
        f'"previous_path_y":{format_floats(path_y)},"end_path_s":{f(end_path_s)},'
        f'"end_path_d":{f(end_path_d)},"sensor_fusion":[{",".join(rows)}]}}]'
    )


def fragments(text: str, size: int = FRAGMENT_BYTES) -> list[str]:
    """Split an ASCII text message into the fragments websocket-sharp sends (<= size bytes)."""
    return [text[i : i + size] for i in range(0, len(text), size)] or [""]


class Action(Enum):
    """What the simulator does with one server frame."""

    CONTROL = "control"  # apply the path, then emit telemetry
    MANUAL = "manual"  # emit telemetry
    PONG = "pong"  # reply "3" to the server's ping
    PING_ANSWERED = "ping_answered"  # the server answered our "2"
    OPEN = "open"  # engine.io OPEN with a sid: a second "open" event, one extra telemetry
    IGNORE = "ignore"  # silently ignored, nothing follows (harmless: 40, 41, 6, 1)
    STALL = "stall"  # handler threw or event unknown: no telemetry follows (the loop stalls)
    DROP = "drop"  # the real client throws in the parser and drops the connection (1006)


@dataclass(frozen=True)
class ServerFrame:
    """The classification of one frame, with the control path when it is a valid control."""

    action: Action
    reason: str = ""
    next_x: list[float] = field(default_factory=list)
    next_y: list[float] = field(default_factory=list)


def _reject_constant(name: str) -> float:
    # json.loads gives NaN/Infinity as floats: keep them, the control check below rejects them.
    return float(name)


def parse_server_message(message: str | bytes) -> ServerFrame:
    """Classify a frame the way the simulator's Decoder/Parser/CommandServer treat it."""
    if isinstance(message, bytes):
        return ServerFrame(Action.DROP, "binary frame: the simulator's Decoder throws and drops")
    if message == "":
        return ServerFrame(Action.DROP, "empty text frame: the Decoder throws and drops")
    if not message[0].isdigit():
        return ServerFrame(
            Action.DROP, f"text frame not starting with a digit ({message[:20]!r}): Decoder drops"
        )
    head = message[0]
    if message == PING:
        return ServerFrame(Action.PONG)
    if message == PONG:
        return ServerFrame(Action.PING_ANSWERED)
    if head == "0":
        try:
            body = json.loads(message[1:]) if len(message) > 1 else None
        except ValueError:
            body = None
        if isinstance(body, dict) and "sid" in body:
            return ServerFrame(Action.OPEN, "engine.io OPEN: a second open event, one extra chain")
        return ServerFrame(Action.DROP, "engine.io OPEN without a sid: NullReference, drops")
    if head == "4":
        if len(message) == 1:
            return ServerFrame(Action.DROP, "bare '4': the Decoder throws and drops")
        if message[1] != "2":
            return ServerFrame(Action.IGNORE)  # 40, 41 and other socket.io packets: no handler
        return _parse_event(message[2:])
    return ServerFrame(Action.IGNORE)


def _parse_event(payload: str) -> ServerFrame:
    try:
        value = json.loads(payload, parse_constant=_reject_constant)
    except ValueError:
        return ServerFrame(Action.DROP, f"42 payload is not valid JSON ({payload[:40]!r}): drops")
    if not isinstance(value, list) or not value or not isinstance(value[0], str):
        return ServerFrame(Action.DROP, '42 payload is not ["event", {...}]: the Parser drops')
    if len(value) > 2:
        return ServerFrame(Action.DROP, "42 array has more than 2 elements: the Parser drops")
    event = value[0]
    if len(value) == 2 and not isinstance(value[1], dict):
        kind = "null" if value[1] is None else type(value[1]).__name__
        return ServerFrame(
            Action.DROP, f'42["{event}",{kind}]: data is not a JSON object, the Parser drops'
        )
    data = value[1] if len(value) == 2 else {}
    if event == "manual":
        return ServerFrame(Action.MANUAL)
    if event != "control":
        return ServerFrame(Action.STALL, f"unknown event {event!r}: ignored, no telemetry follows")
    return _parse_control(data)


def _parse_control(data: dict[str, object]) -> ServerFrame:
    xs, ys = data.get("next_x"), data.get("next_y")
    for key, arr in (("next_x", xs), ("next_y", ys)):
        if arr is None:
            return ServerFrame(Action.STALL, f"control without {key}: NullReference, stall")
        if not isinstance(arr, list):
            return ServerFrame(Action.STALL, f"control {key} is not an array: stall")
    assert isinstance(xs, list) and isinstance(ys, list)
    if len(ys) < len(xs):
        return ServerFrame(
            Action.STALL,
            f"control next_y has {len(ys)} values for {len(xs)} in next_x: index error, stall",
        )
    out_x: list[float] = []
    out_y: list[float] = []
    for i in range(len(xs)):
        for key, v, out in (("next_x", xs[i], out_x), ("next_y", ys[i], out_y)):
            if isinstance(v, bool) or not isinstance(v, int | float):
                return ServerFrame(
                    Action.STALL,
                    f"control {key}[{i}] is {json.dumps(v)[:20]} (not a number): float.Parse "
                    "throws, stall",
                )
            if not math.isfinite(v):
                return ServerFrame(
                    Action.STALL, f"control {key}[{i}] is {v}: re-printed as a string, stall"
                )
            out.append(float(v))
    return ServerFrame(Action.CONTROL, next_x=out_x, next_y=out_y)
