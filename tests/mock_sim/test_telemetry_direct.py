"""The direct telemetry (no text round trip) against the wire codec, the reference.

`wire.wire_numbers` must give, for any number, exactly what a JSON decoder gets from the
printed frame; `World.telemetry_direct` must give, for any world state, the object that
`World.telemetry` (print, then `json.loads`) gives: the same keys and shapes, every number
equal bit for bit (integral ones and -0 included), the wire's strings for NaN and infinities.
`World.path_head` must give previous_path's length and first point as that frame has them.
"""

from __future__ import annotations

import contextlib
import json
import math
import struct
import warnings
from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import wire
from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper

EDGES = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e-6,
    9.999999e-7,
    1e-7,
    1e7,
    9999999.0,
    9999999.5,
    999999.94,
    123456.75,
    1e-45,
    1.17549435e-38,
    3.4028235e38,
    1e39,
    -1e39,
    math.nan,
    math.inf,
    -math.inf,
    *[10.0**e for e in range(-12, 13)],
    *[float(np.nextafter(np.float32(10.0**e), np.float32(0.0))) for e in range(-8, 9)],
    *[float(np.nextafter(np.float32(10.0**e), np.float32(1e30))) for e in range(-8, 9)],
]
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(width=32, allow_nan=False, allow_infinity=False),
    st.floats(min_value=-1e4, max_value=1e4),
    st.sampled_from(EDGES),
)


def _decoded(value: float) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # float32 overflow, as on the wire
        return json.loads(wire.format_float(value))


def _same_number(wire_value: Any, direct_value: Any) -> bool:
    """Equal as the decoder's value: strings equal, numbers equal bit for bit as floats."""
    if isinstance(wire_value, str):
        return direct_value == wire_value
    if not isinstance(direct_value, float):
        return False
    return struct.pack("<d", float(wire_value)) == struct.pack("<d", direct_value)


def assert_same_object(wire_obj: dict[str, Any], direct: dict[str, Any]) -> None:
    assert list(direct) == list(wire_obj)
    for key, value in wire_obj.items():
        if key == "sensor_fusion":
            assert len(direct[key]) == len(value)
            for wire_row, direct_row in zip(value, direct[key], strict=True):
                assert type(direct_row[0]) is int and direct_row[0] == wire_row[0]
                assert len(direct_row) == len(wire_row) == 7
                for a, b in zip(wire_row[1:], direct_row[1:], strict=True):
                    assert _same_number(a, b), (key, wire_row, direct_row)
        elif isinstance(value, list):
            assert len(direct[key]) == len(value), key
            for a, b in zip(value, direct[key], strict=True):
                assert _same_number(a, b), (key, a, b)
        else:
            assert _same_number(value, direct[key]), (key, value, direct[key])


def assert_same_head(wire_obj: dict[str, Any], head: tuple[int, float, float] | None) -> None:
    """`path_head`: previous_path's length and first point as the wire gives them; None when
    the path is empty or that point is a string on the wire (NaN, infinities)."""
    px, py = wire_obj["previous_path_x"], wire_obj["previous_path_y"]
    if not px or isinstance(px[0], str) or isinstance(py[0], str):
        assert head is None
        return
    assert head is not None
    n_prev, x, y = head
    assert n_prev == len(px) == len(py)
    assert _same_number(px[0], x) and _same_number(py[0], y), (px[0], py[0], head)


def assert_same_frame(sim: MockSim) -> None:
    """`telemetry_direct` and `path_head` against the wire's frame."""
    wire_obj = sim.telemetry()
    assert_same_object(wire_obj, sim.telemetry_direct())
    assert_same_head(wire_obj, sim.path_head())


@given(st.lists(numbers, max_size=40))
def test_wire_numbers_equal_the_printed_and_parsed_numbers(values: list[float]) -> None:
    direct = wire.wire_numbers(values)
    assert len(direct) == len(values)
    for value, got in zip(values, direct, strict=True):
        assert _same_number(_decoded(value), got), (value, wire.format_float(value), got)


def test_wire_numbers_on_the_edges() -> None:
    for value, got in zip(EDGES, wire.wire_numbers(EDGES), strict=True):
        assert _same_number(_decoded(value), got), (value, got)
    assert (
        wire.wire_numbers([-0.0]) == [0.0] and math.copysign(1.0, wire.wire_numbers([-0.0])[0]) > 0
    )


_SIMS: dict[str, MockSim] = {}


def _sim(traffic: str) -> MockSim:
    if traffic not in _SIMS:
        _SIMS[traffic] = MockSim(None, traffic, 0)
    return _SIMS[traffic]


@settings(max_examples=40, deadline=None)
@given(
    traffic=st.sampled_from(["udacity", "dense"]),
    seed=st.integers(0, 2**31 - 1),
    drive_ticks=st.integers(0, 400),
    ticks_per_cycle=st.sampled_from([1, 3, 10]),
    path_offset_m=st.floats(-3.0, 3.0),
)
def test_direct_equals_the_wire_while_driving(
    traffic: str, seed: int, drive_ticks: int, ticks_per_cycle: int, path_offset_m: float
) -> None:
    """States a lap really goes through: traffic spawning, the path consumed, lane offsets."""
    sim = _sim(traffic)
    sim.reset(seed)
    driver = LaneKeeper(sim.track)
    consumed = 0
    while sim.ticks < drive_ticks:
        x, y = driver.points(consumed)
        sim.apply_control([v + path_offset_m for v in x], y)
        sim.advance(ticks_per_cycle)
        consumed += ticks_per_cycle
        assert_same_frame(sim)
    assert_same_frame(sim)


@settings(max_examples=60, deadline=None)
@given(
    ego=st.lists(numbers, min_size=4, max_size=4),
    path=st.lists(st.tuples(numbers, numbers), max_size=60),
    cars=st.lists(st.tuples(numbers, numbers, numbers), max_size=12),
    seed=st.integers(0, 1000),
)
def test_direct_equals_the_wire_over_arbitrary_states(
    ego: list[float],
    path: list[tuple[float, float]],
    cars: list[tuple[float, float, float]],
    seed: int,
) -> None:
    """Any ego pose and speed, any path left (NaN, huge, tiny, -0), any traffic positions."""
    sim = _sim("udacity")
    sim.reset(seed)
    world = sim.world
    world.x, world.y, world.yaw_rad, world.speed_mps = ego
    world.path_x = [p[0] for p in path]
    world.path_y = [p[1] for p in path]
    world.path_i = 0
    tr = world.traffic
    for i, (x, y, v) in enumerate(cars[: len(tr.x)]):
        tr.x[i], tr.y[i], tr.v[i] = x, y, v
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # NaN/inf arithmetic in the Frenet code
        wire_obj = sim.telemetry()
        direct = sim.telemetry_direct()
        head = sim.path_head()
    assert_same_object(wire_obj, direct)
    assert_same_head(wire_obj, head)


control_op = st.one_of(
    st.tuples(st.just("drive"), st.floats(-3.0, 3.0)),  # the lane keeper, offset sideways
    st.tuples(st.just("resend"), st.integers(0, 5)),  # previous path back plus new points
    st.tuples(st.just("jump"), st.integers(0, 10**6)),  # a path that does not continue
    st.tuples(st.just("empty"), st.just(0)),
    st.tuples(st.just("bad"), st.sampled_from([math.nan, math.inf, -math.inf, 1e39])),
    st.tuples(st.just("set"), st.lists(st.tuples(numbers, numbers), max_size=20)),
    st.tuples(st.just("tick"), st.integers(0, 12)),
    st.tuples(st.just("reset"), st.integers(0, 2**31 - 1)),
)


def _apply(sim: MockSim, driver: LaneKeeper, op: tuple[str, Any], consumed: int) -> None:
    kind, arg = op
    if kind == "drive":
        x, y = driver.points(consumed)
        sim.apply_control([v + arg for v in x], y)
    elif kind == "resend":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # after a set path beyond float32
            tel = sim.telemetry_direct()
        x = [v for v in tel["previous_path_x"] if isinstance(v, float)]
        y = [v for v in tel["previous_path_y"] if isinstance(v, float)]
        m = min(len(x), len(y))
        new_x, new_y = driver.points(consumed + m, arg)
        sim.apply_control(x[:m] + new_x, y[:m] + new_y)
    elif kind == "jump":
        x, y = driver.points(arg % 3000)
        sim.apply_control(x, y)
    elif kind == "empty":
        sim.apply_control([], [])
    elif kind == "bad":
        x, y = driver.points(consumed)
        x[len(x) // 2] = arg
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # 1e39: float32 overflow
            with contextlib.suppress(ValueError):
                sim.apply_control(x, y)
    elif kind == "set":  # a path no control could give (NaN, huge, tiny), set directly
        sim.world.path_x = [p[0] for p in arg]
        sim.world.path_y = [p[1] for p in arg]
        sim.world.path_i = 0
    elif kind == "tick":
        w = sim.world
        if all(abs(v) < 3.4e38 for v in w.path_x[w.path_i :] + w.path_y[w.path_i :]):
            sim.advance(arg)  # (a set path beyond float32 is no state a control can give)
    else:
        sim.reset(arg)


@settings(max_examples=60, deadline=None)
@given(
    traffic=st.sampled_from(["udacity", "dense"]),
    seed=st.integers(0, 2**31 - 1),
    warmup_ticks=st.integers(0, 300),
    ops=st.lists(control_op, min_size=1, max_size=25),
)
def test_direct_equals_the_wire_over_control_sequences(
    traffic: str, seed: int, warmup_ticks: int, ops: list[tuple[str, Any]]
) -> None:
    """The caches of the direct build (path wire values by value, waypoint hints, each car's
    last answer) are invisible: after any sequence of controls (continuing, re-sending the
    path left, not continuing, empty, rejected), ticks, directly set paths and resets, the
    frame equals the wire's. The sim is shared between examples, so the caches also carry
    over from one example to the next."""
    sim = _sim(traffic)
    sim.reset(seed)
    driver = LaneKeeper(sim.track)
    consumed = 0
    while sim.ticks < warmup_ticks:
        x, y = driver.points(consumed)
        sim.apply_control(x, y)
        sim.advance(3)
        consumed += 3
    for op in ops:
        _apply(sim, driver, op, consumed)
        if op[0] == "tick":
            consumed += op[1]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # set paths: NaN/inf arithmetic
            assert_same_frame(sim)


def test_the_numpy_form_serves_a_track_the_direct_build_cannot() -> None:
    """A zero-length segment would divide by zero in the direct build's Python floats: such a
    track is served by `_telemetry_direct_numpy`, equal to the wire too."""
    sim = MockSim(None, "udacity", 3)
    driver = LaneKeeper(sim.track)
    sim.telemetry_direct()  # builds the direct telemetry's caches
    direct = sim.world._direct
    assert direct is not None and direct.usable
    direct.cars.usable = False  # as for a track with a zero-length segment
    for consumed in range(0, 200, 5):
        x, y = driver.points(consumed)
        sim.apply_control(x, y)
        sim.advance(5)
        assert_same_object(sim.telemetry(), sim.telemetry_direct())
