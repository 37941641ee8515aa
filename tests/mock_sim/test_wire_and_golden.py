"""Frame printing, the golden first frame (PROTOCOL.md §3.1) and the server-frame classifier."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mock_sim import wire
from mock_sim.api import MockSim

GOLDEN_PREFIX = '42["telemetry",{"x":909.48,"y":1128.67,"yaw":0,"speed":0,"s":124.833'
GOLDEN_ROWS = {
    0: [0, 775.99, 1421.6, 0, 0, 6721.839, -277.6729],
    1: [1, 775.8, 1425.2, 0, 0, 6719.219, -280.1494],
    11: [11, 762.1, 1441.7, 0, 0, 6653.453, -280.8947],
}


def test_golden_first_frame_on_the_real_map(real_map_path) -> None:
    frame = MockSim(real_map_path).telemetry_frame()
    assert frame.startswith(GOLDEN_PREFIX)
    assert " " not in frame
    body = json.loads(frame[2:])
    assert body[0] == "telemetry"
    data = body[1]
    assert list(data) == list(wire.TELEMETRY_KEYS)
    assert abs(data["s"] - 124.8336) < 5e-4 and abs(data["d"] - 6.164833) < 5e-4
    tail = ',"previous_path_x":[],"previous_path_y":[],"end_path_s":0,"end_path_d":0,'
    assert tail in frame
    assert isinstance(data["yaw"], int) and isinstance(data["end_path_s"], int)
    rows = data["sensor_fusion"]
    assert [r[0] for r in rows] == list(range(12))
    for i, expected in GOLDEN_ROWS.items():
        assert rows[i][:5] == expected[:5]  # id, x, y, vx, vy exactly
        assert rows[i][5] == pytest.approx(expected[5], abs=2e-3)
        assert rows[i][6] == pytest.approx(expected[6], abs=2e-4)
    assert all(-292 <= r[6] <= -268 and 6653 <= r[5] <= 6722 for r in rows)


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (909.48, "909.48"),
        (124.8336, "124.8336"),
        (-277.6729, "-277.6729"),
        (0.0, "0"),
        (-0.0, "0"),
        (11.0, "11"),
        (1.234568e-05, "1.234568E-05"),
        (6721.839, "6721.839"),
        (float("nan"), '"NaN"'),
        (float("-inf"), '"INFINITY"'),
    ],
)
def test_numbers_print_like_csharp_float(value: float, text: str) -> None:
    assert wire.format_float(value) == text


def test_vectorised_control_parse_matches_scalar() -> None:
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.uniform(-3000, 3000, 5000), rng.uniform(-1, 1, 500) * 1e-3])
    fast = wire.parse_control_floats(values)
    slow = np.array([wire.parse_control_float(v) for v in values], dtype=np.float32)
    assert np.array_equal(fast, slow)


def test_fragments_are_at_most_1016_bytes() -> None:
    text = "42" + "x" * 2500
    parts = wire.fragments(text)
    assert [len(p) for p in parts] == [1016, 1016, 470]
    assert "".join(parts) == text


A = wire.Action


@pytest.mark.parametrize(
    ("message", "action", "reason_part"),
    [
        ('42["control",{"next_x":[1,2],"next_y":[3,4]}]', A.CONTROL, ""),
        ('42["control",{"next_x":[],"next_y":[]}]', A.CONTROL, ""),
        ('42["control",{"next_x":["909.9"],"next_y":[1]}]', A.STALL, "not a number"),
        ('42["control",{"next_x":[NaN],"next_y":[1]}]', A.STALL, "nan"),
        ('42["control",{"next_x":[1]}]', A.STALL, "without next_y"),
        ('42["control",{"next_x":[1,2],"next_y":[1]}]', A.STALL, "next_y has 1 values"),
        ('42["steer",{}]', A.STALL, "unknown event"),
        ('42["manual",{}]', A.MANUAL, ""),
        ('42["manual"]', A.MANUAL, ""),
        ('42["manual",null]', A.DROP, "not a JSON object"),
        ('42["control",[1,2]]', A.DROP, "not a JSON object"),
        ('42["manual",{},{}]', A.DROP, "more than 2"),
        ('0{"sid":"abc"}', A.OPEN, ""),
        ("0", A.DROP, "without a sid"),
        ("40", A.IGNORE, ""),
        ("2", A.PONG, ""),
        ("3", A.PING_ANSWERED, ""),
        ("", A.DROP, "empty"),
        ("4", A.DROP, "bare"),
        ("hello", A.DROP, "digit"),
        (b"\x00", A.DROP, "binary"),
    ],
)
def test_server_frames_are_classified_like_the_simulator(message, action, reason_part) -> None:
    frame = wire.parse_server_message(message)
    assert frame.action is action
    assert reason_part.lower() in frame.reason.lower()
