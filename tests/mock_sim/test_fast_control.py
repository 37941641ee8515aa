"""The simulator's one-call kernels per frame give the bits of the code they replace.

- `control_parse.parse_trim_kernel` (the control's parse and trim in one pass, the reference's
  numpy scale 10 ** (6 - floor(log10 |v|)) by a table): against its own source, and
  `parse_and_trim` against its earlier form (numpy's logarithms and powers, then
  `_round_and_trim`; kept below as the reference); the table against numpy's expression for
  every float32 near each decade threshold, at any position in an array (the whole range,
  every float32 in (0, 1e6), is checked by scripts/prove_control_decades.py);
- `frame_kernel.frame_kernel` (the cars' Frenet and the frame's wire numbers in one call):
  against its own source and against the two kernels it replaces, and
  `DirectTelemetry.build` against its earlier form (kept below) while driving;
- World.ego_frenet (the tick's, reused by the frame) against frenet_from_waypoint;
- `plan_kernel.commit_kernel` (a traffic plan's commit): against its own source and the numpy
  form it replaced (`TrafficState._commit_chords`), and whole worlds with either.
"""

from __future__ import annotations

import math
import struct
import warnings
from fractions import Fraction
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import control_parse, frenet
from mock_sim import traffic_state as ts
from mock_sim.api import MockSim
from mock_sim.control_parse import (
    _TABLES,
    HIGH_DECADE,
    LOW_DECADE,
    _abs_in_range,
    _round_and_trim,
    decade_tables,
    parse_and_trim,
    parse_control_pair,
    parse_trim_kernel,
)
from mock_sim.direct_telemetry import MPS_TO_MPH, DirectTelemetry
from mock_sim.driver import LaneKeeper
from mock_sim.frame_kernel import frame_kernel
from mock_sim.fusion_frenet import CarFrenet, car_frenet_kernel
from mock_sim.plan_kernel import commit_kernel
from mock_sim.track import load_track
from mock_sim.traffic_state import TrafficState
from mock_sim.wire_fast import frame_f32_kernel, wire_numbers_f32
from tests.conftest import REAL_MAP_PATH
from tests.mock_sim.reference_kernels import frame_wire_kernel

MAP_PATH = REAL_MAP_PATH if REAL_MAP_PATH.is_file() else None
TRACK = load_track(MAP_PATH)


def _bits(a: np.ndarray) -> bytes:
    """Bytes of a float array with every NaN as the one quiet NaN (NaN payloads are not kept
    by arithmetic; every other value is, signed zeros included)."""
    a = np.asarray(a)
    if a.dtype.kind == "f" and np.isnan(a).any():
        a = np.where(np.isnan(a), np.nan, a)
    return bytes(a.dtype.str, "ascii") + a.tobytes()


# -- the control parse ----------------------------------------------------------------------


def _parse_and_trim_earlier(
    values: list[float], n: int, x: float, y: float
) -> tuple[np.ndarray, int] | None:
    """parse_and_trim as it was before parse_trim_kernel (the reference)."""
    v = np.array(values, dtype=np.float32).astype(np.float64)
    a, usual = _abs_in_range(v)
    if usual:
        scale = 10.0 ** (6.0 - np.floor(np.log10(a)))
        return _round_and_trim(v, scale, n, x, y)
    both = parse_control_pair(values)
    if both is None:
        return None
    dist = np.hypot(both[:n] - x, both[n:] - y)
    best = int(dist.argmin())
    start = best + 1 if best != 0 or dist[0] == 0.0 else 0
    return both, start


def _near_thresholds(ulps: int) -> np.ndarray:
    """Every positive float32 below 1e6 within `ulps` of a decade threshold, as float64."""
    centres = _TABLES[0].astype(np.float32).view(np.uint32).astype(np.int64)
    bits = np.unique((centres[:, None] + np.arange(-ulps, ulps + 1)[None, :]).ravel())
    top = int(np.array(1e6, dtype=np.float32).view(np.uint32))
    bits = bits[(bits > 0) & (bits < top)]
    return bits.astype(np.uint32).view(np.float32).astype(np.float64)


def _decade_neighbours() -> list[float]:
    """Float32 values around every threshold (both signs), and a few usual coordinates."""
    near = _near_thresholds(3).tolist()
    return [*near, *(-v for v in near), 909.48, 1128.67, 2345.678, 0.5]


control_value = st.one_of(
    st.floats(min_value=100.0, max_value=3000.0),  # map coordinates, the usual case
    st.floats(min_value=-2e6, max_value=2e6),
    st.floats(min_value=1e-45, max_value=1e-30),  # subnormal and tiny float32
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**7), 10**7),
    st.sampled_from([*_decade_neighbours(), 0.0, -0.0, 1e6, 999999.94, 1e39, math.nan]),
)


def test_decade_thresholds_are_exact() -> None:
    """tables[0, j] is the smallest float32 at or above 10 ** (LOW_DECADE + j)."""
    low = _TABLES[0]
    assert low.size == HIGH_DECADE - LOW_DECADE + 1
    for j, t in enumerate(low.tolist()):
        exact = Fraction(10) ** (LOW_DECADE + j)
        f = np.float32(t)
        assert float(f) == t and Fraction(t) >= exact
        below = np.nextafter(f, np.float32(0.0))
        assert Fraction(float(below)) < exact
    assert low[0] == 2.0**-149  # every nonzero float32 magnitude has a decade


def test_table_scales_equal_numpys_near_every_threshold() -> None:
    """Every float32 within 2**12 ulps of a threshold (the only places where a logarithm a
    few ulps off could move the floor; beyond them |log10 a - k| > 2e-4): numpy's scale,
    computed as the reference does, is the table's entry for the decade, and the kernel's
    parsed values are the reference's."""
    a = _near_thresholds(1 << 12)
    want = 10.0 ** (6.0 - np.floor(np.log10(a)))
    got = _TABLES[1][np.searchsorted(_TABLES[0], a, side="right") - 1]
    assert _bits(got) == _bits(want)
    for v in (a, -a):
        out, _, usual = parse_trim_kernel(v.astype(np.float32), 0, 0.0, 0.0, _TABLES)
        ref = (np.rint(v * want) / want).astype(np.float32).astype(np.float64)
        assert usual and _bits(out) == _bits(ref)


@pytest.mark.parametrize("length", [1, 2, 3, 7, 8, 9, 15, 16, 17, 31, 100])
def test_numpys_scale_does_not_depend_on_the_position(length: int) -> None:
    """numpy's vector loops (body, tail, unaligned start) give every value the same scale,
    so one table entry per decade can stand for it at any index of a control."""
    values = _near_thresholds(8)
    want = _TABLES[1][np.searchsorted(_TABLES[0], values, side="right") - 1]
    buf = np.empty(length + 8)
    spots = np.arange(length)
    for r in range(0, values.size, 3):
        idx = (r + spots) % values.size
        arr = buf[r % 8 : r % 8 + length]
        arr[:] = values[idx]
        assert _bits(10.0 ** (6.0 - np.floor(np.log10(arr)))) == _bits(want[idx])


def test_the_trust_check_matches_numpy() -> None:
    """decade_tables trusts the table exactly where numpy's floors are the decades at each
    threshold and just below it."""
    tables, trusted = decade_tables()
    assert _bits(tables) == _bits(_TABLES)
    low = tables[0]
    below = np.nextafter(low.astype(np.float32), np.float32(0.0)).astype(np.float64)
    k = np.arange(LOW_DECADE, HIGH_DECADE + 1)
    expected = bool(
        (np.floor(np.log10(low)) == k).all() and (np.floor(np.log10(below[1:])) == k[1:] - 1).all()
    )
    assert trusted == expected


@settings(max_examples=400, deadline=None)
@given(
    points=st.lists(st.tuples(control_value, control_value), min_size=1, max_size=40),
    car=st.tuples(st.floats(min_value=100.0, max_value=3000.0), control_value),
)
def test_parse_trim_kernel_matches_its_source(
    points: list[tuple[float, float]], car: tuple[float, float]
) -> None:
    n = len(points)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # beyond float32: inf
        v32 = np.array([p[0] for p in points] + [p[1] for p in points], dtype=np.float32)
    x, y = float(car[0]), float(car[1])
    out, start, usual = parse_trim_kernel(v32, n, x, y, _TABLES)
    out_src, start_src, usual_src = parse_trim_kernel.py_func(v32, n, x, y, _TABLES)
    assert (start, usual) == (start_src, usual_src)
    if usual:  # else the values are unset
        assert _bits(out) == _bits(out_src)


@settings(max_examples=400, deadline=None)
@given(
    points=st.lists(st.tuples(control_value, control_value), min_size=1, max_size=40),
    car=st.tuples(st.floats(min_value=100.0, max_value=3000.0), control_value),
    trusted=st.booleans(),
)
def test_parse_and_trim_matches_the_earlier_form(
    points: list[tuple[float, float]], car: tuple[float, float], trusted: bool
) -> None:
    """Both branches of parse_and_trim (the table, or numpy's logarithms where the table is
    not trusted) against the earlier form."""
    n = len(points)
    values = [p[0] for p in points] + [p[1] for p in points]
    x, y = float(car[0]), float(car[1])
    saved = control_parse._TABLES_TRUSTED
    control_parse._TABLES_TRUSTED = trusted
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            got = parse_and_trim(values, n, x, y)
            want = _parse_and_trim_earlier(values, n, x, y)
    finally:
        control_parse._TABLES_TRUSTED = saved
    if want is None:
        assert got is None
    else:
        assert got is not None and got[1] == want[1] and _bits(got[0]) == _bits(want[0])


def test_parse_and_trim_on_every_decade_neighbour() -> None:
    """Each value near a threshold, alone, among map coordinates, and at the end of a path."""
    for value in _decade_neighbours():
        for group in ([value, 1.0], [value, 1234.5678, 98.765432, 5.0], [*[900.5] * 9, value]):
            n = len(group) // 2
            got = parse_and_trim(group, n, 900.0, 1100.0)
            want = _parse_and_trim_earlier(group, n, 900.0, 1100.0)
            assert got is not None and want is not None
            assert got[1] == want[1] and _bits(got[0]) == _bits(want[0]), group


# -- the frame kernel -----------------------------------------------------------------------


frame_value = st.one_of(
    st.floats(min_value=-3000.0, max_value=3000.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-7, 1e39, -1e39, math.nan, math.inf]),
)
road_xy = st.sampled_from(range(len(TRACK.xl))).flatmap(
    lambda w: st.tuples(
        st.floats(TRACK.xl[w] - 20.0, TRACK.xl[w] + 20.0),
        st.floats(TRACK.yl[w] - 20.0, TRACK.yl[w] + 20.0),
    )
)


@st.composite
def frame_inputs(draw: st.DrawFn) -> dict[str, Any]:
    """A plan of `columns` ticks for n cars (on the road or anywhere), the current column, the
    chord directions, a path and its slice, and a CarFrenet whose cache saw an earlier frame."""
    n = draw(st.integers(0, 7))
    columns = draw(st.integers(1, 4))
    xy = [draw(st.one_of(road_xy, st.tuples(frame_value, frame_value))) for _ in range(n)]
    pxy = np.empty((2, n, columns))
    for k, (x, y) in enumerate(xy):
        for j in range(columns):
            step = draw(st.sampled_from([0.0, 0.3, -1.5]))
            pxy[0, k, j], pxy[1, k, j] = x + j * step, y - j * step
    pv = np.array(draw(st.lists(frame_value, min_size=n * columns, max_size=n * columns)))
    pnext = np.array(draw(st.lists(st.booleans(), min_size=n * columns, max_size=n * columns)))
    m = draw(st.integers(0, 10))
    path = np.array(draw(st.lists(frame_value, min_size=2 * m, max_size=2 * m)), dtype=float)
    skip = draw(st.integers(0, m))
    return {
        "scalars": tuple(draw(st.tuples(*[frame_value] * 8))),
        "pxy": pxy,
        "pv": pv.reshape(n, columns),
        "pnext": pnext.reshape(n, columns).astype(np.bool_),
        "col": draw(st.integers(0, columns - 1)),
        "has_next": draw(st.booleans()),
        "u": np.array(draw(st.lists(frame_value, min_size=2 * n, max_size=2 * n))).reshape(2, n),
        "u2": np.array(draw(st.lists(frame_value, min_size=2 * n, max_size=2 * n))).reshape(2, n),
        "path": path,
        "x_at": skip,
        "y_at": m + skip,
        "n_path": m - skip,
        "earlier_col": draw(st.integers(0, columns - 1)),
    }


def _car_frenet(n: int, args: dict[str, Any]) -> CarFrenet:
    """A CarFrenet whose cache holds the answers for the plan's column earlier_col."""
    cars = CarFrenet(TRACK, DirectTelemetry(TRACK, n).nearest, n)
    j = args["earlier_col"]
    with np.errstate(all="ignore"):
        cars.frenet(args["pxy"][0, :, j].copy(), args["pxy"][1, :, j].copy())
    return cars


def _kernel_call(f: Any, args: dict[str, Any], cars: CarFrenet) -> tuple[np.ndarray, int]:
    a = args
    with np.errstate(all="ignore"):
        return f(  # type: ignore[no-any-return]
            a["scalars"],
            a["pxy"],
            a["pv"],
            a["pnext"],
            a["col"],
            a["has_next"],
            a["u"],
            a["u2"],
            *cars.kernel_args,
            a["path"],
            a["x_at"],
            a["y_at"],
            a["n_path"],
        )


def _two_kernels(args: dict[str, Any], cars: CarFrenet) -> tuple[np.ndarray, int]:
    """The frame as it was computed before frame_kernel: car_frenet_kernel on the column's
    positions, then frame_wire_kernel on the cars as the traffic properties give them."""
    a, col = args, args["col"]
    n = a["pxy"].shape[1]
    xs, ys = a["pxy"][0, :, col], a["pxy"][1, :, col]
    near = cars.nearest
    with np.errstate(all="ignore"):
        car_frenet_kernel(
            np.asarray(xs, dtype=np.float64),
            np.asarray(ys, dtype=np.float64),
            TRACK.x,
            TRACK.y,
            near.near_d,
            near.near_w,
            near.reach_a,
            cars._wp_dir,
            cars._seg,
            cars.hint,
            cars.last_x,
            cars.last_y,
            cars.last_s,
            cars.last_d,
        )
        on_next = a["pnext"][:, col] if a["has_next"] else np.zeros(n, dtype=bool)
        u, u2 = a["u"], a["u2"]
        fleet = (xs, ys, a["pv"][:, col], on_next, u[0], u[1], u2[0], u2[1])
        fleet += (cars.last_s, cars.last_d)
        out, n_bad = frame_wire_kernel(
            a["scalars"], fleet, a["path"], a["x_at"], a["y_at"], a["n_path"]
        )
    return out, n_bad


@settings(max_examples=300, deadline=None)
@given(args=frame_inputs())
def test_frame_kernel_matches_its_source_and_the_two_kernels(args: dict[str, Any]) -> None:
    n = args["pxy"].shape[1]
    runs = [_car_frenet(n, args) for _ in range(3)]
    got = _kernel_call(frame_kernel, args, runs[0])
    src = _kernel_call(frame_kernel.py_func, args, runs[1])
    two = _two_kernels(args, runs[2])
    for other in (src, two):
        assert _bits(got[0]) == _bits(other[0]) and got[1] == other[1]
    for other in runs[1:]:  # the caches left behind
        assert runs[0].hint.tolist() == other.hint.tolist()
        assert _bits(runs[0].last) == _bits(other.last)


def _earlier_build(direct: DirectTelemetry, w: Any) -> dict[str, Any]:
    """DirectTelemetry.build as it was before frame_kernel (the reference)."""
    t = direct.track
    tr = w.traffic
    x, y = w.x, w.y
    i = w.path_i
    left_x, left_y = w.path_x[i:], w.path_y[i:]
    c = direct.nearest.closest(x, y, w.wp)
    if left_x:
        end_s, end_d = frenet.frenet_from_waypoint(
            t, float(np.float32(left_x[-1])), float(np.float32(left_y[-1])), c
        )
    else:
        end_s, end_d = 0.0, 0.0
    s, d = frenet.frenet_from_waypoint(t, x, y, c)
    car_x, car_y = tr.x, tr.y
    car_s, car_d = direct.cars.frenet(car_x, car_y)
    yaw_deg = math.degrees(w.yaw_rad) % 360.0
    scalars = (x, y, yaw_deg, w.speed_mps * MPS_TO_MPH, s, d, end_s, end_d)
    n_path = len(left_x)
    kept = w.path_values_of()
    if kept is not None:
        path, x_at, y_at = kept[0], kept[1] + i, kept[2] + i
    else:
        path, x_at, y_at = np.array(left_x + left_y, dtype=np.float64), 0, n_path
    cars = (car_x, car_y, tr.v, tr.j_next, tr.ux, tr.uy, tr.ux2, tr.uy2, car_s, car_d)
    args = (scalars, cars, path, x_at, y_at, n_path)
    out, n_bad = frame_wire_kernel(*args)
    v = wire_numbers_f32(frame_f32_kernel(*args)) if n_bad else out.tolist()
    n = direct.n_cars
    path_at = 8 + 6 * n
    rows = [[k, *(v[8 + j * n + k] for j in range(6))] for k in range(n)]
    return {
        "x": v[0],
        "y": v[1],
        "yaw": v[2],
        "speed": v[3],
        "s": v[4],
        "d": v[5],
        "previous_path_x": v[path_at : path_at + n_path],
        "previous_path_y": v[path_at + n_path :],
        "end_path_s": v[6],
        "end_path_d": v[7],
        "sensor_fusion": rows,
    }


def _encoded(obj: Any) -> Any:
    """Every float as its bits (and its type), for exact comparison of two frames."""
    if isinstance(obj, float):
        return ("f", struct.pack("<d", obj))
    if isinstance(obj, dict):
        return {k: _encoded(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_encoded(v) for v in obj]
    return (type(obj).__name__, obj)


@pytest.mark.parametrize(
    ("traffic", "ticks_per_frame", "seed"),
    [("udacity", 1, 0), ("udacity", 3, 1), ("dense", 1, 2), ("dense", 3, 0)],
)
def test_build_matches_the_earlier_build_while_driving(
    traffic: str, ticks_per_frame: int, seed: int
) -> None:
    """A lap's frames (traffic planning, committing, spawning; the path consumed), then a
    state beyond the wire's exact range (a car at 1e39: the printer's rule)."""
    sim = MockSim(MAP_PATH, traffic, seed)
    world = sim.world
    reference = DirectTelemetry(sim.track, sim.config.n_cars)
    driver = LaneKeeper(sim.track)
    consumed = 0
    while sim.ticks < 600:
        x, y = driver.points(consumed)
        sim.apply_control(x, y)
        sim.advance(ticks_per_frame)
        consumed += ticks_per_frame
        assert _encoded(world.telemetry_direct()) == _encoded(_earlier_build(reference, world))
    world.traffic.x[0] = 1e39
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        got = world.telemetry_direct()
        want = _earlier_build(reference, world)
    assert got["sensor_fusion"][0][1] == "INFINITY"
    assert _encoded(got) == _encoded(want)


# -- the commit of a traffic plan's column --------------------------------------------------


# Chord lengths: mostly usual ones, a zero now and then (the kernel declines those).
chord_length = st.integers(0, 9).map(lambda r: 0.0 if r == 0 else 5.0 * r + 0.3)


@st.composite
def commit_inputs(draw: st.DrawFn) -> dict[str, Any]:
    """A plan column over n cars: distances along the chord (some past its end: crossing),
    chord lengths (zero ones too), waypoints, lane offsets, chord geometry."""
    n = draw(st.integers(0, 9))
    columns = draw(st.integers(1, 3))
    n_wp = len(TRACK.xl)
    length = np.array(draw(st.lists(chord_length, min_size=n, max_size=n)))
    pnext = np.array(draw(st.lists(st.booleans(), min_size=n * columns, max_size=n * columns)))
    pd = np.array(draw(st.lists(st.floats(-5.0, 80.0), min_size=n * columns, max_size=n * columns)))
    return {
        "pd": pd.reshape(n, columns),
        "pnext": pnext.reshape(n, columns).astype(np.bool_),
        "j": draw(st.integers(0, columns - 1)),
        "length": length,
        "length2": np.array(draw(st.lists(chord_length, min_size=n, max_size=n))),
        "k": np.array(
            draw(st.lists(st.integers(0, n_wp - 1), min_size=n, max_size=n)), dtype=np.int64
        ),
        "lat": np.array(
            draw(st.lists(st.sampled_from([2.0, 6.0, 10.0, 7.3]), min_size=n, max_size=n))
        ),
        "a": np.array(draw(st.lists(frame_value, min_size=2 * n, max_size=2 * n))).reshape(2, n),
        "a2": np.array(draw(st.lists(frame_value, min_size=2 * n, max_size=2 * n))).reshape(2, n),
        "u": np.array(draw(st.lists(frame_value, min_size=2 * n, max_size=2 * n))).reshape(2, n),
        "u2": np.array(draw(st.lists(frame_value, min_size=2 * n, max_size=2 * n))).reshape(2, n),
    }


_NEXT_WP = np.roll(np.arange(len(TRACK.xl)), -1)
_TRACK_XY = np.stack((TRACK.x, TRACK.y))
_TRACK_NXY = np.stack((TRACK.nx, TRACK.ny))
_MUTABLE = ("length", "length2", "k", "a", "a2", "u", "u2")


def _commit_call(f: Any, args: dict[str, Any]) -> tuple[Any, ...]:
    a = {
        name: value.copy() if isinstance(value, np.ndarray) else value
        for name, value in args.items()
    }
    with np.errstate(all="ignore"):
        out, done = f(
            a["pd"],
            a["pnext"],
            a["j"],
            a["length"],
            a["length2"],
            a["k"],
            _NEXT_WP,
            a["a"],
            a["a2"],
            a["u"],
            a["u2"],
            a["lat"],
            _TRACK_XY,
            _TRACK_NXY,
        )
    return (out if done else None, done, *(a[name] for name in _MUTABLE))


@settings(max_examples=300, deadline=None)
@given(args=commit_inputs())
def test_commit_kernel_matches_its_source_and_the_numpy_form(args: dict[str, Any]) -> None:
    got = _commit_call(commit_kernel, args)
    src = _commit_call(commit_kernel.py_func, args)
    assert got[1] == src[1]
    if got[1]:
        assert all(
            _bits(x) == _bits(y) for x, y in zip(got, src, strict=True) if isinstance(x, np.ndarray)
        )
    else:  # declined: nothing changed
        assert all(_bits(x) == _bits(args[name]) for x, name in zip(got[2:], _MUTABLE, strict=True))
        return
    # The numpy form on a stand-in state holding the same arrays.
    state = SimpleNamespace(
        **{name: v.copy() for name, v in args.items() if isinstance(v, np.ndarray)}
    )
    state._pd, state._pnext = state.pd, state.pnext
    state._a, state._a2, state._u, state._u2 = state.a, state.a2, state.u, state.u2
    state._next_wp, state._next_wp_l = _NEXT_WP, _NEXT_WP.tolist()
    state._track_xy, state._track_nxy, state.track = _TRACK_XY, _TRACK_NXY, TRACK
    state.ax, state.ay = state._a
    state.ux, state.uy = state._u
    for name in ("_commit_chords", "_cross_few", "_next_chords"):
        setattr(state, name, getattr(TrafficState, name).__get__(state))
    with np.errstate(all="ignore"):
        state._commit_chords(args["j"])
    want = (state.f, state.length, state.length2, state.k, state._a, state._a2, state._u, state._u2)
    assert all(_bits(x) == _bits(y) for x, y in zip((got[0], *got[2:]), want, strict=True))


def _traffic_state(sim: MockSim) -> bytes:
    tr = sim.world.traffic
    rows = [tr.x, tr.y, tr.v, tr.lat, tr.lat_target, tr.f, tr.length, tr.length2]
    rows += [*tr._a, *tr._a2, *tr._u, *tr._u2]
    return np.stack(rows).tobytes() + tr.k.tobytes() + tr.active.tobytes()


@pytest.mark.parametrize(
    ("traffic", "n_cars", "ticks_per_frame", "seed"),
    [("udacity", None, 1, 0), ("dense", None, 3, 1), ("dense", None, 1, 2), ("udacity", 60, 3, 3)],
)
def test_world_with_commit_kernel_matches_the_earlier_commit(
    traffic: str, n_cars: int | None, ticks_per_frame: int, seed: int
) -> None:
    """Two worlds, one committing by the numpy form: the same traffic after every frame
    (crossings, lane changes in dense traffic, many cars crossing at once)."""
    sims = [MockSim(MAP_PATH, traffic, seed, n_cars=n_cars, start="scattered") for _ in range(2)]
    kernel_calls = []

    def numpy_commit(*args: Any) -> tuple[np.ndarray, bool]:
        kernel_calls.append(args[2])
        return np.empty(0), False  # declined: _commit takes the numpy form

    driver = LaneKeeper(sims[0].track)
    consumed = 0
    original = ts.commit_kernel
    while sims[0].ticks < 1200:
        x, y = driver.points(consumed)
        for k, sim in enumerate(sims):
            ts.commit_kernel = original if k == 0 else numpy_commit  # type: ignore[assignment]
            try:
                sim.apply_control(x, y)
                sim.advance(ticks_per_frame)
            finally:
                ts.commit_kernel = original
        consumed += ticks_per_frame
        assert _traffic_state(sims[0]) == _traffic_state(sims[1])
    assert kernel_calls  # the reference world did commit by the numpy form


@pytest.mark.parametrize(("traffic", "ticks_per_frame"), [("udacity", 1), ("dense", 3)])
def test_the_ego_frenet_kept_is_frenet_from_waypoint(traffic: str, ticks_per_frame: int) -> None:
    """World.ego_frenet, which telemetry_direct reuses, is frenet_from_waypoint's answer for
    its point and waypoint after every frame (reset included), and a frame built with it
    equals one built without it (the point moved by hand: no reuse)."""
    sim = MockSim(MAP_PATH, traffic, 4)
    world = sim.world
    driver = LaneKeeper(sim.track)
    consumed = 0
    reused = 0
    for frame in range(300):
        fx, fy, fc, fs, fd = world.ego_frenet
        assert (fs, fd) == frenet.frenet_from_waypoint(sim.track, fx, fy, fc) or math.isnan(fs)
        direct = world._direct
        if direct is not None and fx is world.x:
            reused += fc == direct.nearest.closest(world.x, world.y, world.wp)
        got = _encoded(world.telemetry_direct())
        world.x += 0.0  # a new float object, the same value: the frame computes the Frenet
        assert got == _encoded(world.telemetry_direct())
        if frame % 50 == 49:
            sim.reset(frame)
            consumed = 0
            continue
        x, y = driver.points(consumed)
        sim.apply_control(x, y)
        sim.advance(ticks_per_frame)
        consumed += ticks_per_frame
    assert reused > 200
