"""The sans-I/O session and the frame codec: golden frames, the bad-input corpus, properties."""

from __future__ import annotations

import json
import logging
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge.frames import (
    ControlRejected,
    DataTelemetry,
    Ignored,
    Invalid,
    NullTelemetry,
    Ping,
    decode_frame,
    encode_control,
)
from bridge.protocol import EMPTY_CONTROL_FRAME, BridgeSession
from bridge.reasonlog import ReasonLog
from bridge.samples import (
    FIRST_FRAME,
    LOCALE_1351_FRAME,
    LOCALE_RAW_FRAME,
    MALFORMED_FRAMES,
    NULL_FRAME,
    telemetry_frame,
)
from planner.errors import MapMismatchError
from planner.messages import MAX_CONTROL_POINTS, Control, Telemetry
from tests.bridge.helpers import (
    FIXED_CONTROL_FRAME,
    MANUAL,
    FixedController,
    ScriptedController,
)

# -- golden frames (PROTOCOL.md §3) --------------------------------------------------------


def test_first_frame_decodes_to_the_values_on_the_wire() -> None:
    decoded = decode_frame(FIRST_FRAME)
    assert isinstance(decoded, DataTelemetry)
    t = decoded.telemetry
    assert (t.x_m, t.y_m, t.yaw_deg, t.speed_mph) == (909.48, 1128.67, 0.0, 0.0)
    assert (t.s_m, t.d_m, t.end_path_s_m, t.end_path_d_m) == (124.8336, 6.164833, 0.0, 0.0)
    assert t.previous_path_x == () and t.previous_path_y == ()
    assert [row[0] for row in t.sensor_fusion] == list(range(12))
    assert t.sensor_fusion[0] == (0, 775.99, 1421.6, 0, 0, 6721.839, -277.6729)
    assert t.sensor_fusion[11] == (11, 762.1, 1441.7, 0, 0, 6653.453, -280.8947)


def test_golden_exchange_byte_for_byte() -> None:
    controller = FixedController()
    session = BridgeSession(controller)
    assert session.receive_text(FIRST_FRAME) == [FIXED_CONTROL_FRAME]
    assert session.receive_text(NULL_FRAME) == ['42["manual",{}]']
    assert session.receive_text("2") == ["3"]
    assert len(controller.seen) == 1  # null frames never reach the controller
    c = session.counters
    assert (c.controls_sent, c.manuals_sent, c.null_frames, c.pings) == (1, 1, 1, 1)
    assert c.frames_answered == 2 and c.frames_received == 3


def test_control_encoding_is_compact_json_numbers() -> None:
    frame = encode_control(Control(next_x=(909.9, 1, 1e-05), next_y=(1128.67, 2, -3.5)))
    # orjson prints 1e-05 as 0.00001 (the same number for any JSON parser; bridge/frames.py).
    assert frame == '42["control",{"next_x":[909.9,1,0.00001],"next_y":[1128.67,2,-3.5]}]'
    assert encode_control(Control((), ())) == EMPTY_CONTROL_FRAME


def test_ints_where_floats_are_expected_and_extra_keys_are_fine() -> None:
    decoded = decode_frame(telemetry_frame(x=1000, speed=0, extra_key="ignored"))
    assert isinstance(decoded, DataTelemetry)
    assert decoded.telemetry.x_m == 1000.0


def test_valid_edge_frames_get_a_control() -> None:
    # F18 empty path and empty sensor_fusion; F09 leading whitespace/BOM; F20 duplicate keys.
    dup = FIRST_FRAME.replace('"x":909.48,', '"x":1.0,"x":909.48,')
    for text in (
        telemetry_frame(path_points=0, sensor_fusion=[]),
        " \ufeff" + FIRST_FRAME,
        FIRST_FRAME + "\n",
        dup,
    ):
        session = BridgeSession(FixedController())
        assert session.receive_text(text) == [FIXED_CONTROL_FRAME], text[:40]
    assert decode_frame(dup).telemetry.x_m == 909.48  # type: ignore[union-attr]


def test_decode_classifies_non_telemetry_frames() -> None:
    assert decode_frame("2") == Ping()
    assert decode_frame(NULL_FRAME) == NullTelemetry()
    for text in ("3", "40", "41", "1", "", "6", '43["x"]'):
        assert isinstance(decode_frame(text), Ignored), text


# -- the malformed corpus (RELIABILITY.md §4) -----------------------------------------------


def test_corpus_is_large_enough() -> None:
    assert len(MALFORMED_FRAMES) >= 40
    assert len({kind for kind, _, _ in MALFORMED_FRAMES}) == len(MALFORMED_FRAMES)


@pytest.mark.parametrize(("kind", "text", "answered"), MALFORMED_FRAMES, ids=lambda v: str(v)[:30])
def test_each_malformed_frame_gets_manual_or_nothing(kind: str, text: str, answered: bool) -> None:
    controller = FixedController()
    session = BridgeSession(controller)
    assert session.receive_text(text) == ([MANUAL] if answered else [])
    assert controller.seen == []  # nothing invalid reaches the controller
    if answered:
        assert isinstance(decode_frame(text), Invalid)


def test_corpus_on_one_session_then_probe(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="bridge")
    session = BridgeSession(FixedController(), reason_log=ReasonLog(logging.getLogger("bridge")))
    expected = 0
    for _, text, answered in MALFORMED_FRAMES:
        replies = session.receive_text(text)
        expected += answered
        assert len(replies) == int(answered)
    assert session.counters.frames_answered == expected
    assert sum(session.counters.invalid_frames.values()) == expected
    assert session.receive_text(FIRST_FRAME) == [FIXED_CONTROL_FRAME]  # probe_ok
    for record in caplog.records:
        assert record.exc_info is None, record.getMessage()
        assert "\n" not in record.getMessage()
        assert "Traceback" not in record.getMessage()
        assert len(record.getMessage()) < 600
    assert not [r for r in caplog.records if "internal error" in r.getMessage()]


def test_reasons_name_the_problem() -> None:
    reasons = {
        kind: decode_frame(text).reason  # type: ignore[union-attr]
        for kind, text, answered in MALFORMED_FRAMES
        if answered
    }
    assert reasons["F15 missing speed"] == "missing:speed"
    assert reasons["F15 missing sensor_fusion"] == "missing:sensor_fusion"
    assert reasons["F14 true"] == "wrong_type:speed"
    assert reasons["F14 NaN string"] == "wrong_type:x"
    assert reasons["F10 NaN literal"] == "non_finite_literal"
    assert reasons["F11 1e999"] == "non_finite:s"
    assert reasons["F12 5000-digit int"] == "huge_number"
    assert reasons["F13 deep nesting"] == "too_deep"
    assert reasons["F16 negative speed"] == "implausible:speed"
    assert reasons["F17 length mismatch"] == "path_length_mismatch"
    assert reasons["F19 duplicate ids"] == "sensor_id_duplicate"
    assert reasons["F19 short row"] == "bad_row:sensor_fusion"


def test_locale_corrupted_frames_get_the_hint(caplog: pytest.LogCaptureFixture) -> None:
    for text in (LOCALE_1351_FRAME, LOCALE_RAW_FRAME):
        decoded = decode_frame(text)
        assert isinstance(decoded, Invalid) and decoded.locale_suspect, decoded
    assert not decode_frame(telemetry_frame(s=1e6)).locale_suspect  # type: ignore[union-attr]
    caplog.set_level(logging.WARNING, logger="bridge")
    session = BridgeSession(FixedController(), reason_log=ReasonLog(logging.getLogger("bridge")))
    assert session.receive_text(LOCALE_RAW_FRAME) == [MANUAL]
    hints = [r for r in caplog.records if "LC_ALL=C" in r.getMessage()]
    assert len(hints) == 1


def test_same_problem_is_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="bridge")
    clock = [0.0]
    log = ReasonLog(logging.getLogger("bridge"), repeat_after_s=60.0, clock=lambda: clock[0])
    session = BridgeSession(FixedController(), reason_log=log)
    bad = telemetry_frame(speed="12.3")
    for _ in range(100):
        assert session.receive_text(bad) == [MANUAL]
    session.receive_text('42["telemetry",[]]')
    messages = [r.getMessage() for r in caplog.records]
    assert len([m for m in messages if "wrong_type:speed" in m]) == 1
    assert len([m for m in messages if "payload_not_object" in m]) == 1
    clock[0] = 61.0
    session.receive_text(bad)
    again = [r.getMessage() for r in caplog.records if "wrong_type:speed" in r.getMessage()]
    assert len(again) == 2 and "(99 more since)" in again[1]


def test_log_excerpt_is_escaped_and_truncated(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="bridge")
    session = BridgeSession(FixedController(), reason_log=ReasonLog(logging.getLogger("bridge")))
    session.receive_text('42["telemetry",\n"\ud800' + "x" * 5000)
    (record,) = caplog.records
    message = record.getMessage()
    assert "\n" not in message and "\\n" in message and "\\ud800" in message
    assert len(message) < 400 and "(5018 chars)" in message


# -- controller failures ------------------------------------------------------------------


def test_map_mismatch_says_pass_map_and_does_not_drive(caplog: pytest.LogCaptureFixture) -> None:
    def mismatch(telemetry: Telemetry) -> Control:
        raise MapMismatchError("x, y are 812 m from the map's point for s, d")

    caplog.set_level(logging.WARNING, logger="bridge")
    session = BridgeSession(
        ScriptedController(mismatch), reason_log=ReasonLog(logging.getLogger("bridge"))
    )
    for _ in range(5):
        assert session.receive_text(FIRST_FRAME) == [MANUAL]
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "--map PATH" in lines[0] and "highway_map.csv" in lines[0]
    assert session.counters.controller_errors["map_mismatch"] == 5
    assert session.counters.controls_sent == 0


def test_controller_exception_keeps_the_loop_alive(caplog: pytest.LogCaptureFixture) -> None:
    calls = {"n": 0}

    def flaky(telemetry: Telemetry) -> Control:
        calls["n"] += 1
        if calls["n"] in (1, 3):
            raise ZeroDivisionError("boom")
        return Control((1.0,), (2.0,))

    caplog.set_level(logging.WARNING, logger="bridge")
    session = BridgeSession(
        ScriptedController(flaky), reason_log=ReasonLog(logging.getLogger("bridge"))
    )
    # Before any control: an empty control, so the simulator keeps sending data (PROTOCOL §2).
    assert session.receive_text(FIRST_FRAME) == [EMPTY_CONTROL_FRAME]
    assert session.receive_text(FIRST_FRAME) == ['42["control",{"next_x":[1.0],"next_y":[2.0]}]']
    assert session.receive_text(FIRST_FRAME) == [MANUAL]  # afterwards: manual
    assert session.counters.controller_errors["ZeroDivisionError"] == 2
    assert all(r.exc_info is None for r in caplog.records)
    assert len([r for r in caplog.records if "ZeroDivisionError" in r.getMessage()]) == 1


@pytest.mark.parametrize(
    ("control", "reason"),
    [
        (Control((1.0, float("nan")), (1.0, 2.0)), "non_finite:next_x"),
        (Control((1.0,), (float("inf"),)), "non_finite:next_y"),
        (Control((1.0, 2.0), (1.0,)), "length_mismatch"),
        (Control(("909.9",), (1.0,)), "not_a_number:next_x"),  # type: ignore[arg-type]
        (Control((True,), (1.0,)), "not_a_number:next_x"),
        (Control((10**400,), (1.0,)), "implausible:next_x"),
        (
            Control((1.0,) * (MAX_CONTROL_POINTS + 1), (1.0,) * (MAX_CONTROL_POINTS + 1)),
            "too_many_points",
        ),
        (Control("12", "12"), "wrong_type:next_x"),  # type: ignore[arg-type]
        (None, "not_a_control"),
    ],
    ids=lambda v: str(v)[:30],
)
def test_bad_controls_are_never_sent(control: Control, reason: str) -> None:
    with pytest.raises(ControlRejected) as caught:
        encode_control(control)
    assert caught.value.reason == reason
    session = BridgeSession(ScriptedController(lambda t: control))
    assert session.receive_text(FIRST_FRAME) == [EMPTY_CONTROL_FRAME]  # keeps data coming
    assert session.receive_text(FIRST_FRAME) == [MANUAL]  # the loop is alive now
    assert session.counters.rejected_controls[reason] == 2


def test_numpy_values_are_converted() -> None:
    np = pytest.importorskip("numpy")
    frame = encode_control(Control(np.array([1.5, 2.0]), (np.float32(3.0), np.int64(4))))  # type: ignore[arg-type]
    assert frame == '42["control",{"next_x":[1.5,2.0],"next_y":[3.0,4.0]}]'


def test_binary_frames_are_ignored() -> None:
    session = BridgeSession(FixedController())
    assert session.receive_bytes(b"\x00\x01") == []
    assert session.counters.binary_frames == 1


# -- properties -------------------------------------------------------------------------------

_MUTATION = st.tuples(
    st.integers(min_value=0, max_value=len(FIRST_FRAME)),
    st.integers(min_value=0, max_value=40),
    st.text(max_size=12),
)


def _mutate(base: str, cut: tuple[int, int, str]) -> str:
    start, length, insert = cut
    return base[:start] + insert + base[start + length :]


_FRAMES = st.one_of(
    st.text(max_size=200),
    st.text(max_size=200).map(lambda s: "42" + s),
    _MUTATION.map(lambda cut: _mutate(FIRST_FRAME, cut)),
    st.lists(_MUTATION, min_size=1, max_size=4).map(
        lambda cuts: _apply_all(telemetry_frame(path_points=3), cuts)
    ),
)


def _apply_all(base: str, cuts: list[tuple[int, int, str]]) -> str:
    for cut in cuts:
        base = _mutate(base, cut)
    return base


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=_FRAMES)
def test_decode_never_raises(text: str) -> None:
    decoded = decode_frame(text)
    if text.lstrip(" \t\r\n\ufeff").startswith("42"):
        assert isinstance(decoded, DataTelemetry | NullTelemetry | Invalid)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(texts=st.lists(_FRAMES, max_size=8))
def test_every_42_frame_gets_exactly_one_answer(texts: list[str]) -> None:
    session = BridgeSession(FixedController(), reason_log=ReasonLog(logging.getLogger("quiet")))
    for text in texts:
        replies = session.receive_text(text)
        stripped = text.lstrip(" \t\r\n\ufeff")
        if stripped.startswith("42"):
            assert len(replies) == 1
            assert replies[0] in (MANUAL, FIXED_CONTROL_FRAME)
        elif stripped == "2":
            assert replies == ["3"]
        else:
            assert replies == []
        for reply in replies:
            assert not reply.startswith(("0", "40"))


_NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**20), max_value=10**20),
)


@settings(max_examples=300, deadline=None)
@given(xs=st.lists(_NUMBER, max_size=60), ys=st.lists(_NUMBER, max_size=60))
def test_encoded_controls_hold_only_finite_numbers(xs: list[float], ys: list[float]) -> None:
    try:
        frame = encode_control(Control(tuple(xs), tuple(ys)))
    except ControlRejected:
        return
    assert frame.startswith('42["control",{"next_x":[') and frame.endswith("}]")
    name, body = json.loads(frame[2:])
    assert name == "control" and len(body["next_x"]) == len(body["next_y"]) == len(xs)
    for value in body["next_x"] + body["next_y"]:
        assert isinstance(value, int | float) and math.isfinite(value)
