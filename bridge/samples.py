"""Reference frames for tests and benchmarks: the simulator's exact frames and a bad-input corpus.

`FIRST_FRAME` is the real simulator's first telemetry frame (PROTOCOL.md §3.1; the twelve
parked-car rows recovered from the locale-broken copy in udacity/sdc-issue-reports#1351),
`LOCALE_1351_FRAME` that broken copy itself. `MALFORMED_FRAMES` holds one or more frames for
each kind of RELIABILITY.md §4 (F03, F05-F21, F24) as `(kind, text, answered)`: `answered` tells
whether the frame starts with `42` and so must get exactly one reply (`42["manual",{}]`).
"""

from __future__ import annotations

import json

_PARKED_ROWS = (
    "[0,775.99,1421.6,0,0,6721.839,-277.6729],[1,775.8,1425.2,0,0,6719.219,-280.1494],"
    "[2,775.8,1429,0,0,6716.599,-282.9019],[3,775.8,1432.9,0,0,6713.911,-285.7268],"
    "[4,775.8,1436.3,0,0,6711.566,-288.1896],[5,775.8,1441.7,0,0,6661.772,-291.7797],"
    "[6,762.1,1421.6,0,0,6711.778,-268.964],[7,762.1,1425.2,0,0,6709.296,-270.7039],"
    "[8,762.1,1429,0,0,6663.543,-273.1828],[9,762.1,1432.9,0,0,6660.444,-275.5511],"
    "[10,762.1,1436.3,0,0,6657.743,-277.6157],[11,762.1,1441.7,0,0,6653.453,-280.8947]"
)
FIRST_FRAME = (
    '42["telemetry",{"x":909.48,"y":1128.67,"yaw":0,"speed":0,"s":124.8336,"d":6.164833,'
    '"previous_path_x":[],"previous_path_y":[],"end_path_s":0,"end_path_d":0,'
    f'"sensor_fusion":[{_PARKED_ROWS}]}}]'
)
NULL_FRAME = '42["telemetry",null]'
PING = "2"
# The frame as quoted in sdc-issue-reports#1351 (decimal commas split every number).
LOCALE_1351_FRAME = (
    '42["telemetry",{"d":164833,"end_path_d":0,"end_path_s":0,"previous_path_x":[],'
    '"previous_path_y":[],"s":8336,"sensor_fusion":[[0,775,99,1421,6,0,0,6721,839,-277,6729],'
    "[1,775,8,1425,2,0,0,6719,219,-280,1494],[2,775,8,1429,0,0,6716,599,-282,9019],"
    "[3,775,8,1432,9,0,0,6713,911,-285,7268],[4,775,8,1436,3,0,0,6711,566,-288,1896],"
    "[5,775,8,1441,7,0,0,6661,772,-291,7797],[6,762,1,1421,6,0,0,6711,778,-268,964],"
    "[7,762,1,1425,2,0,0,6709,296,-270,7039],[8,762,1,1429,0,0,6663,543,-273,1828],"
    "[9,762,1,1432,9,0,0,6660,444,-275,5511],[10,762,1,1436,3,0,0,6657,743,-277,6157],"
    '[11,762,1,1441,7,0,0,6653,453,-280,8947]],"speed":0,"x":48,"y":67,"yaw":0}]'
)
# What a decimal-comma locale puts on the wire before any parser touches it.
LOCALE_RAW_FRAME = (
    FIRST_FRAME.replace("909.48", "909,48")
    .replace("1128.67", "1128,67")
    .replace("124.8336", "124,8336")
)

_BASE: dict[str, object] = json.loads(FIRST_FRAME[2:])[1]


def telemetry_frame(path_points: int = 47, **overrides: object) -> str:
    """A well-formed data telemetry frame in the simulator's format (7 significant digits, no
    spaces, wire key order), with `path_points` points left of the previous path."""
    data = dict(_BASE)
    data.update(
        {
            "x": 1000.123,
            "y": 1130.456,
            "yaw": 1.234567,
            "speed": 47.51234,
            "s": 1234.567,
            "d": 6.012345,
            "previous_path_x": [round(1000.5 + 0.4 * i, 3) for i in range(path_points)],
            "previous_path_y": [round(1130.5 + 0.01 * i, 3) for i in range(path_points)],
            "end_path_s": 1250.123 if path_points else 0,
            "end_path_d": 6.001234 if path_points else 0,
        }
    )
    data.update(overrides)
    return "42" + json.dumps(["telemetry", data], separators=(",", ":"))


def _with(**overrides: object) -> str:
    return telemetry_frame(47, **overrides)


def _without(key: str) -> str:
    data = json.loads(telemetry_frame()[2:])[1]
    del data[key]
    return "42" + json.dumps(["telemetry", data], separators=(",", ":"))


def _raw_field(key: str, raw: str) -> str:
    """A frame with one numeric field replaced by raw JSON text (NaN literals, 1e999, ...)."""
    text = telemetry_frame()
    marker = f'"{key}":'
    start = text.index(marker) + len(marker)
    end = text.index(",", start)
    return text[:start] + raw + text[end:]


_REQUIRED = (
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

MALFORMED_FRAMES: tuple[tuple[str, str, bool], ...] = (
    # F03: empty and truncated frames
    ("F03 empty", "", False),
    ("F03 bare 4", "4", False),
    ("F03 bare 42", "42", True),
    ("F03 42[", "42[", True),
    ("F03 42]", "42]", True),
    # F05: other engine.io / socket.io packets
    ("F05 pong", "3", False),
    ("F05 close", "1", False),
    ("F05 connect", "40", False),
    ("F05 disconnect", "41", False),
    ("F05 upgrade", "5", False),
    ("F05 noop", "6", False),
    ("F05 ack", '43["telemetry",{}]', False),
    # F06: packet id and namespace
    ("F06 packet id", "421" + FIRST_FRAME[2:], True),
    ("F06 namespace", '42/nsp,["telemetry",null]', True),
    # F07: wrong event arrays
    ("F07 object", '42{"a":1}', True),
    ("F07 empty array", "42[]", True),
    ("F07 no payload", '42["telemetry"]', True),
    ("F07 numeric name", "42[123,{}]", True),
    ("F07 unknown event", '42["foo",{}]', True),
    ("F07 array payload", '42["telemetry",[]]', True),
    ("F07 string payload", '42["telemetry","x"]', True),
    ("F07 three elements", '42["telemetry",{},{}]', True),
    # F09: trailing garbage
    ("F09 trailing garbage", FIRST_FRAME + "xyz", True),
    # F10-F13: numbers json.loads lets through or chokes on
    ("F10 NaN literal", _raw_field("x", "NaN"), True),
    ("F10 Infinity literal", _raw_field("speed", "Infinity"), True),
    ("F10 -Infinity literal", _raw_field("yaw", "-Infinity"), True),
    ("F11 1e999", _raw_field("s", "1e999"), True),
    ("F11 -1e999", _raw_field("d", "-1e999"), True),
    ("F12 5000-digit int", _raw_field("x", "9" * 5000), True),
    ("F12 4000-digit int", _raw_field("y", "9" * 4000), True),
    ("F13 deep nesting", "42" + "[" * 10_000 + "]" * 10_000, True),
    ("F13 deep nesting in field", _raw_field("x", "[" * 5_000 + "]" * 5_000), True),
    # F14: wrong types for numbers
    ("F14 numeric string", _with(x="909.48"), True),
    ("F14 true", _with(speed=True), True),
    ("F14 null", _with(yaw=None), True),
    ("F14 list", _with(s=[]), True),
    ("F14 object", _with(d={}), True),
    ("F14 NaN string", _with(x="NaN"), True),
    ("F14 INFINITY string", _with(speed="INFINITY"), True),
    ("F14 NEGINFINITY string", _with(yaw="NEGINFINITY"), True),
    # F15: every required key missing, one at a time
    *((f"F15 missing {key}", _without(key), True) for key in _REQUIRED),
    # F16: implausible values
    ("F16 negative speed", _with(speed=-5), True),
    ("F16 speed 500 mph", _with(speed=500), True),
    ("F16 yaw 1000", _with(yaw=1000), True),
    ("F16 d 50", _with(d=50), True),
    ("F16 s 1e6", _with(s=1e6), True),
    ("F16 x 1e9", _with(x=1e9), True),
    # F17: previous path problems
    ("F17 length mismatch", _with(previous_path_y=[1.0]), True),
    (
        "F17 too many points",
        _with(previous_path_x=[1.0] * 1001, previous_path_y=[1.0] * 1001),
        True,
    ),
    ("F17 string point", _with(previous_path_x=["1.0"], previous_path_y=[1.0]), True),
    ("F17 path not a list", _with(previous_path_x=7), True),
    # F19: sensor fusion rows
    ("F19 short row", _with(sensor_fusion=[[0, 1, 2]]), True),
    (
        "F19 11-field row",
        _with(sensor_fusion=[[0, 775, 99, 1421, 6, 0, 0, 6721, 839, -277, 6729]]),
        True,
    ),
    ("F19 101 rows", _with(sensor_fusion=[[i, 1, 2, 3, 4, 5, 6] for i in range(101)]), True),
    (
        "F19 duplicate ids",
        _with(sensor_fusion=[[1, 1, 2, 3, 4, 5, 6], [1, 1, 2, 3, 4, 5, 6]]),
        True,
    ),
    ("F19 fractional id", _with(sensor_fusion=[[1.5, 1, 2, 3, 4, 5, 6]]), True),
    ("F19 NaN string in row", _with(sensor_fusion=[[1, 1, 2, 3, 4, 5, "NaN"]]), True),
    ("F19 rows not a list", _with(sensor_fusion="rows"), True),
    # F21: lone surrogate where a number belongs (must not break logging)
    ("F21 lone surrogate", _raw_field("x", '"\\ud800"'), True),
    # F24: locale-corrupted frames
    ("F24 sdc-issue-reports#1351", LOCALE_1351_FRAME, True),
    ("F24 raw decimal commas", LOCALE_RAW_FRAME, True),
)
