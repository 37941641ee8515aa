"""The simulator's compiled kernels (numba) give the bits of the code they replace.

Each kernel is checked twice: against its own source (`kernel.py_func`, run by the
interpreter), bytes equal, over arbitrary inputs (NaN, infinities and signed zeros included
where the callers can pass them); and the world that uses them against the same world run
with the earlier numpy/float forms (the block plan's and the candidates' numpy forms kept
here, `plan_numpy` and `near_numpy`; Traffic.sense past its compiled branch), state equal
after every tick. The traffic digest
(scripts/traffic_digest.py) and the lap fingerprint rely on it.
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace
from typing import Any

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim.api import MockSim
from mock_sim.control_parse import (
    _abs_in_range,
    _round_and_trim,
    parse_and_trim,
    parse_control_pair,
)
from mock_sim.direct_telemetry import nearest_waypoints
from mock_sim.driver import LaneKeeper
from mock_sim.frenet import MAP_CENTRE_XY
from mock_sim.fusion_frenet import CarFrenet, car_frenet_kernel
from mock_sim.plan_kernel import near_kernel, np_max, np_min, plan_kernel
from mock_sim.sense_kernel import NEEDS_NUMPY, SENSED, sense_kernel
from mock_sim.track import Track, load_track
from mock_sim.traffic_config import (
    BRAKE_FULL_MPS2,
    DRAG_PER_S,
    DT_S,
    LANE_CHANGE_RATE_MPS,
    MPS_TO_MPH,
    SENSE_TICKS,
)
from mock_sim.wire_fast import (
    _DECADES,
    _SCALE,
    frame_f32_kernel,
    wire_f32_kernel,
    wire_fallback,
    wire_numbers_f32,
)
from tests.conftest import REAL_MAP_PATH
from tests.mock_sim.reference_kernels import frame_wire_kernel

MAP_PATH = REAL_MAP_PATH if REAL_MAP_PATH.is_file() else None
SPECIAL = (0.0, -0.0, 1.0, -1.0, math.inf, -math.inf, math.nan, 1e-300, -5e-324)
any_float = st.one_of(
    st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True, width=64)
)


def _canonical_nan(a: np.ndarray) -> np.ndarray:
    """a with every NaN as the one quiet NaN: where two NaNs meet in a product or a sum, the
    hardware returns one of them, and the compiler may swap the operands (a * b = b * a), so
    a NaN's sign and payload are not kept; every other value is, bit for bit (signed zeros
    included)."""
    if a.dtype.kind != "f" or not np.isnan(a).any():
        return a
    return np.where(np.isnan(a), np.nan, a)


def _same(a: object, b: object) -> bool:
    """Bytes-equal results: arrays (dtype, shape and bytes), floats (their IEEE bits); NaNs
    compare equal whatever their sign and payload (_canonical_nan)."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        a, b = _canonical_nan(a), _canonical_nan(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, str) and isinstance(b, str):  # the wire's NaN and INFINITY
        return a == b
    if isinstance(a, float | int | bool) and isinstance(b, float | int | bool):
        return type(a) is type(b) and _same(np.array([a]), np.array([b]))
    return False


# -- the numpy forms the plan kernels replaced (references, not in the product) ---------------


def plan_numpy(state: Any, tick: int) -> tuple[np.ndarray, ...]:
    """TrafficState._plan_arrays in numpy, as it was before mock_sim.plan_kernel."""
    m = SENSE_TICKS - tick % SENSE_TICKS
    v0 = state.v
    err = state.desired_mph - v0 * MPS_TO_MPH
    # Throttle gain 0.04 per MPH speeding up, 1 per MPH braking; clamped to [-1, 1].
    accel = np.where(err > 0.0, np.minimum(err * 0.04, 1.0) * state._accel_gain, 0.0)
    accel += np.maximum(np.minimum(err, 0.0), -1.0) * BRAKE_FULL_MPS2
    accel -= DRAG_PER_S * v0
    np.minimum(accel, state.safe_accel, out=accel)  # the braking rule (traffic_safety)
    cols = (DT_S * np.arange(1, SENSE_TICKS + 1, dtype=np.float64))[:m]
    pv = v0[:, None] + accel[:, None] * cols[None, :]
    np.minimum(pv, state.vmax[:, None], out=pv)  # parked cars: vmax 0, so they stay
    np.maximum(pv, 0.0, out=pv)
    pd = (state.f * state.length)[:, None] + pv.cumsum(axis=1) * DT_S
    over = pd - state.length[:, None]
    on_next = over >= 0.0
    # Positions as (2, n, m): x and y in one pass.
    pxy = state._a[:, :, None] + state._u[:, :, None] * pd
    if on_next.any():
        pxy = np.where(on_next, state._a2[:, :, None] + state._u2[:, :, None] * over, pxy)
    plat = np.zeros((1, 1))
    if state.changing:
        gap = state.lat_target - state.lat
        reach = LANE_CHANGE_RATE_MPS * cols
        plat = np.minimum(np.maximum(gap[:, None], -reach[None, :]), reach[None, :])  # clip
        # Shift right of the chord direction (ux, uy) -> (uy, -ux).
        pxy[0] += plat * state.uy[:, None]
        pxy[1] -= plat * state.ux[:, None]
    return pv, pd, on_next, pxy, plat


def near_numpy(state: Any, x: float, y: float, r2: float) -> np.ndarray:
    """TrafficState._near in numpy, as it was before mock_sim.plan_kernel's near_kernel."""
    dx = state._px - x
    dy = state._py - y
    near = np.minimum.reduce(dx * dx + dy * dy, axis=1) <= r2
    candidates: np.ndarray = (near & state.active).nonzero()[0]
    return candidates


# -- np_min / np_max: numpy's answers on floats ---------------------------------------------


# The helpers are register_jitable (compiled into their callers); these compile them alone.
_compiled_min = numba.njit(lambda a, b: np_min(a, b))
_compiled_max = numba.njit(lambda a, b: np_max(a, b))


@pytest.mark.parametrize("a", SPECIAL)
@pytest.mark.parametrize("b", SPECIAL)
def test_np_min_max_give_numpys_answers(a: float, b: float) -> None:
    for helper, compiled, ufunc in (
        (np_min, _compiled_min, np.minimum),
        (np_max, _compiled_max, np.maximum),
    ):
        want = ufunc(np.array([a] * 9), np.array([b] * 9))[0]  # an array loop, as the callers
        for form in (compiled, helper):
            got = np.float64(form(a, b))
            assert got.tobytes() == want.tobytes() or (np.isnan(got) and np.isnan(want))


# -- plan_kernel ------------------------------------------------------------------------------


def _plan_inputs(draw: st.DrawFn, n: int, values: st.SearchStrategy[float]) -> dict[str, object]:
    def arr(shape: tuple[int, ...]) -> np.ndarray:
        size = int(np.prod(shape))
        return np.array(draw(st.lists(values, min_size=size, max_size=size))).reshape(shape)

    m_old = draw(st.integers(min_value=1, max_value=SENSE_TICKS))
    return {
        "pv_old": arr((n, m_old)),
        "col": draw(st.integers(min_value=0, max_value=m_old - 1)),
        "desired": arr((n,)),
        "gain": arr((n,)),
        "safe": arr((n,)),
        "vmax": arr((n,)),
        "f": arr((n,)),
        "length": arr((n,)),
        "a": arr((2, n)),
        "u": arr((2, n)),
        "a2": arr((2, n)),
        "u2": arr((2, n)),
        "lat": arr((n,)),
        "lat_target": arr((n,)),
        "m": draw(st.integers(min_value=1, max_value=SENSE_TICKS)),
        "changing": draw(st.booleans()),
    }


@st.composite
def plan_inputs(draw: st.DrawFn) -> dict[str, object]:
    n = draw(st.integers(min_value=0, max_value=6))
    realistic = st.floats(min_value=-50.0, max_value=60.0, allow_nan=False)
    return _plan_inputs(draw, n, draw(st.sampled_from([any_float, realistic])))


def _plan_reference(args: dict[str, object]) -> tuple[np.ndarray, ...]:
    """plan_numpy on the same inputs (the numpy form the kernel replaced)."""
    a, u, a2, u2 = (np.asarray(args[k]) for k in ("a", "u", "a2", "u2"))
    pv_old = np.asarray(args["pv_old"])
    m = int(str(args["m"]))
    state = SimpleNamespace(
        v=pv_old[:, int(str(args["col"]))],
        desired_mph=args["desired"],
        _accel_gain=args["gain"],
        safe_accel=args["safe"],
        vmax=args["vmax"],
        f=args["f"],
        length=args["length"],
        _a=a,
        _u=u,
        _a2=a2,
        _u2=u2,
        ux=u[0],
        uy=u[1],
        changing=args["changing"],
        lat=args["lat"],
        lat_target=args["lat_target"],
    )
    tick = SENSE_TICKS - m  # a tick whose block has m ticks left
    with np.errstate(all="ignore"):
        out = plan_numpy(state, tick)
    return out


@settings(max_examples=300, deadline=None)
@given(args=plan_inputs())
def test_plan_kernel_matches_its_source_and_the_numpy_form(args: dict[str, object]) -> None:
    got = plan_kernel(**args)
    with np.errstate(all="ignore"):
        assert _same(got, plan_kernel.py_func(**args))
    assert _same(got, _plan_reference(args))


# -- near_kernel ----------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    n=st.integers(min_value=0, max_value=8),
    m=st.integers(min_value=1, max_value=SENSE_TICKS),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    specials=st.lists(st.tuples(st.integers(0, 200), any_float), max_size=3),
    point=st.tuples(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0)),
    r2=st.one_of(st.floats(min_value=0.0, max_value=2000.0), st.sampled_from([0.0, math.inf])),
)
def test_near_kernel_matches_its_source_and_the_numpy_form(
    n: int,
    m: int,
    seed: int,
    specials: list[tuple[int, float]],
    point: tuple[float, float],
    r2: float,
) -> None:
    rng = np.random.default_rng(seed)
    pxy = rng.uniform(-60.0, 60.0, size=(2, n, m))
    for where, value in specials:
        if pxy.size:
            pxy.flat[where % pxy.size] = value
    active = rng.uniform(size=n) < 0.8
    x, y = point
    got = near_kernel(pxy, active, x, y, r2)
    with np.errstate(all="ignore"):
        assert _same(got, near_kernel.py_func(pxy, active, x, y, r2))
        state = SimpleNamespace(_px=pxy[0], _py=pxy[1], active=active)
        want = near_numpy(state, x, y, r2)
    assert _same(got, want)


# -- sense_kernel ---------------------------------------------------------------------------

TRACK = load_track(MAP_PATH)


@st.composite
def sense_inputs(draw: st.DrawFn) -> tuple[object, ...]:
    """A traffic state of n cars near one spot of the track (so rays hit and braking pairs
    form), some of them active, in any plan column."""
    n = draw(st.integers(min_value=1, max_value=24))
    m = draw(st.integers(min_value=1, max_value=SENSE_TICKS))
    col = draw(st.integers(min_value=0, max_value=m - 1))
    act = np.array(sorted(draw(st.sets(st.integers(0, n - 1), min_size=1))), dtype=np.int64)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    spread = draw(st.sampled_from([5.0, 30.0, 120.0]))
    pxy = 1000.0 + rng.uniform(-spread, spread, size=(2, n, m))
    pv = rng.uniform(0.0, 25.0, size=(n, m))
    angle = rng.uniform(-math.pi, math.pi, size=n)
    u = np.stack((np.cos(angle), np.sin(angle)))
    car_f = rng.uniform(0.0, 1.0, size=n)
    k0 = int(rng.integers(0, TRACK.n))
    k = (k0 + rng.integers(0, 3, size=n)) % TRACK.n
    lanes = np.array([2.0, 6.0, 10.0])
    lat = lanes[rng.integers(0, 3, size=n)] + rng.choice([0.0, 0.0, 1.3], size=n)
    lat_target = np.where(rng.uniform(size=n) < 0.2, lanes[rng.integers(0, 3, size=n)], lat)
    vmax_mph = rng.uniform(0.0, 60.0, size=n)
    length = rng.uniform(5.0, 90.0, size=n)
    tick = int(rng.integers(0, 3000))
    last_change = np.where(rng.uniform(size=n) < 0.5, -(10**9), rng.integers(0, 3000, size=n))
    if draw(st.booleans()):  # a NaN or an infinity where the state can hold one
        where = draw(st.sampled_from(["f", "v", "lat"]))
        bad = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        {"f": car_f, "v": pv[:, col], "lat": lat}[where][int(rng.integers(0, n))] = bad
    track_tables = np.stack((TRACK.s_cum, TRACK.seg_len))
    prev_wp = np.roll(np.arange(TRACK.n), 1)
    ego_s = float(TRACK.s_cum[k0]) + float(rng.uniform(-30.0, 30.0))
    ego = np.array(
        [
            1000.0 + rng.uniform(-spread, spread),
            1000.0 + rng.uniform(-spread, spread),
            rng.uniform(0.0, 25.0),
            ego_s,
            rng.uniform(0.0, 12.0),
            TRACK.max_s,
            1.04,
            0.97,
            float(rng.choice([0.0, 15.0])),
            float(rng.choice([15.0, 30.0, 1e9])),
        ]
    )
    flags = np.array([draw(st.booleans()) for _ in range(3)])
    cars = (car_f, k, lat, lat_target, vmax_mph, length, last_change.astype(np.int64))
    rules = (tick, int(rng.choice([60, 100])), track_tables, prev_wp)
    sin_phase = np.sin(rng.uniform(0.0, 100.0, size=act.size))
    return (act, sin_phase, pxy, pv, col, u, *cars, *rules, ego, flags)


@settings(max_examples=300, deadline=None)
@given(args=sense_inputs())
def test_sense_kernel_matches_its_source(args: tuple[object, ...]) -> None:
    got = sense_kernel(*args)
    with np.errstate(all="ignore"):
        want = sense_kernel.py_func(*args)
    assert got[0] in (SENSED, NEEDS_NUMPY)
    assert got[0] == want[0]
    if got[0] == SENSED:
        assert _same(got[1:], want[1:])


# -- car_frenet_kernel ---------------------------------------------------------------------


class FloatCarFrenet:
    """CarFrenet.frenet as it was before car_frenet_kernel (plain floats, one np.hypot call
    for all the hypotenuses): the reference of the kernel's wrapper."""

    def __init__(self, track: Track, n_cars: int) -> None:
        self.nearest = nearest_waypoints(track)
        self.n_wp = len(track.xl)
        self.wp_dir, self.seg = track.wp_dir_l, track.seg_l
        self.hint = [0] * n_cars
        self.last_x, self.last_y = [math.nan] * n_cars, [math.nan] * n_cars
        self.last_s, self.last_d = [0.0] * n_cars, [0.0] * n_cars

    def frenet(self, xs: list[float], ys: list[float]) -> tuple[list[float], list[float]]:
        cx, cy = MAP_CENTRE_XY
        n, wp_dir, seg = self.n_wp, self.wp_dir, self.seg
        hint, last_x, last_y = self.hint, self.last_x, self.last_y
        moved: list[tuple[int, float, float, float]] = []
        hyp_a: list[float] = []
        hyp_b: list[float] = []
        for i, (px, py) in enumerate(zip(xs, ys, strict=True)):
            if px == last_x[i] and py == last_y[i]:
                continue
            hint[i] = c = self.nearest.closest(px, py, hint[i])
            wx, wy, dirx, diry = wp_dir[c]
            prv = c if (wx - px) * dirx + (wy - py) * diry < 0.0 else (c - 1) % n
            ax, ay, vx, vy, vv, s0 = seg[prv]
            qx, qy = px - ax, py - ay
            t = (qx * vx + qy * vy) / vv
            projx, projy = t * vx, t * vy
            hyp_a += (qx - projx, projx, cx - px, cx - (ax + projx))
            hyp_b += (qy - projy, projy, cy - py, cy - (ay + projy))
            moved.append((i, s0, px, py))
        if moved:
            h = np.hypot(hyp_a, hyp_b).tolist()
            rows = zip(moved, h[0::4], h[1::4], h[2::4], h[3::4], strict=True)
            for (i, s0, px, py), d, along, to_car, to_proj in rows:
                self.last_s[i] = s0 + along
                self.last_d[i] = -d if to_car <= to_proj else d
                last_x[i], last_y[i] = px, py
        return self.last_s, self.last_d


point_coord = st.one_of(
    st.floats(min_value=-500.0, max_value=3500.0),
    st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e300]),
)


@settings(max_examples=200, deadline=None)
@given(
    frames=st.lists(
        st.lists(st.tuples(point_coord, point_coord), min_size=5, max_size=5),
        min_size=1,
        max_size=4,
    ),
    moves=st.lists(st.floats(min_value=-3.0, max_value=3.0), min_size=10, max_size=10),
)
def test_car_frenet_kernel_matches_its_source_and_the_float_loop(
    frames: list[list[tuple[float, float]]], moves: list[float]
) -> None:
    """Five cars over a few frames (some cars still, some moved a little, some anywhere):
    the kernel, its source and the earlier float loop give the same (s, d) and keep the same
    waypoint hints."""
    cars = CarFrenet(TRACK, nearest_waypoints(TRACK), 5)
    source = CarFrenet(TRACK, nearest_waypoints(TRACK), 5)
    floats = FloatCarFrenet(TRACK, 5)
    # Every car on the road, then moved a little (cars 0 and 1 stay), then the frames.
    wps = (0, 30, 60, 90, 120)
    start_x, start_y = [TRACK.xl[k] for k in wps], [TRACK.yl[k] for k in wps]
    moved_x = [x + (moves[j] if j > 1 else 0.0) for j, x in enumerate(start_x)]
    moved_y = [y + (moves[5 + j] if j > 1 else 0.0) for j, y in enumerate(start_y)]
    later = [([p[0] for p in f], [p[1] for p in f]) for f in frames]
    for xs, ys in [(start_x, start_y), (moved_x, moved_y), *later]:
        with np.errstate(all="ignore"):  # far points overflow the reference's squares
            want_s, want_d = floats.frenet(list(xs), list(ys))
        got_s, got_d = cars.frenet(xs, ys)
        near = source.nearest
        with np.errstate(all="ignore"):
            car_frenet_kernel.py_func(
                np.asarray(xs, dtype=np.float64),
                np.asarray(ys, dtype=np.float64),
                TRACK.x,
                TRACK.y,
                near.near_d,
                near.near_w,
                near.reach_a,
                source._wp_dir,
                source._seg,
                source.hint,
                source.last_x,
                source.last_y,
                source.last_s,
                source.last_d,
            )
        assert _same((got_s, got_d), (source.last_s, source.last_d))
        assert _same((got_s, got_d), (np.array(want_s), np.array(want_d)))
        assert cars.hint.tolist() == floats.hint == source.hint.tolist()


# -- wire_f32_kernel ----------------------------------------------------------------------


def _wire_numbers_f32_numpy(v32: np.ndarray) -> list[float | str]:
    """wire_fast.wire_numbers_f32 as it was in numpy, before wire_f32_kernel: the reference
    of the compiled form."""
    v = v32.astype(np.float64)
    a = np.abs(v)
    scale = _SCALE[np.searchsorted(_DECADES, a, side="right")]
    m = a * scale
    ok = (m >= 1e6) & (m < 1e7)
    out = np.rint(v * scale)
    out /= scale
    out += 0.0
    result: list[float | str] = out.tolist()
    size = ok.size
    if np.count_nonzero(ok) != size:
        ok |= m == 0.0
        if np.count_nonzero(ok) != size:
            for i in np.flatnonzero(~ok).tolist():
                result[i] = wire_fallback(float(v[i]))
    return result


float32_value = st.one_of(
    st.floats(width=32),
    st.sampled_from([0.0, -0.0, 1e-6, 9.999999e-7, 1e7, 9999999.0, 0.5, 2.5, -2.5, 1.4e-45]),
    st.floats(min_value=-1e4, max_value=1e4, width=32),
)


@settings(max_examples=400, deadline=None)
@given(values=st.lists(float32_value, max_size=40))
def test_wire_kernel_matches_its_source_and_the_numpy_form(values: list[float]) -> None:
    v32 = np.array(values, dtype=np.float32)
    got = wire_f32_kernel(v32)
    with np.errstate(all="ignore"):
        want = wire_f32_kernel.py_func(v32)
    assert _same(got[:2], want[:2]) and got[2] == want[2]
    with np.errstate(all="ignore"):
        reference = _wire_numbers_f32_numpy(v32)
    fast = wire_numbers_f32(v32)
    assert [type(x) for x in fast] == [type(x) for x in reference]
    assert _same(tuple(fast), tuple(reference))


# -- frame_wire_kernel ----------------------------------------------------------------------


def _frame_numbers_numpy(
    scalars: tuple[float, ...],
    car: dict[str, np.ndarray],
    path_x: list[float],
    path_y: list[float],
) -> tuple[np.ndarray, list[float | str]]:
    """DirectTelemetry.build's numbers as they were before frame_wire_kernel: velocity_rows'
    products, one concatenate to float32, the Frenet part's nan_to_num, wire_numbers_f32."""
    vel = np.where(
        car["on_next"], np.array([car["ux2"], car["uy2"]]), np.array([car["ux"], car["uy"]])
    )
    vel = vel * car["v"]
    columns = (scalars, car["x"], car["y"], vel[0], vel[1], car["s"], car["d"], path_x, path_y)
    buf = np.concatenate(columns, dtype=np.float32)
    n = car["x"].size
    frenet_part = buf[8 + 4 * n : 8 + 6 * n]
    if not np.isfinite(frenet_part).all():
        frenet_part[:] = np.nan_to_num(frenet_part, nan=0.0)
    return buf, wire_numbers_f32(buf)


frame_value = st.one_of(
    st.floats(min_value=-3000.0, max_value=3000.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-7, 1e39, -1e39, math.nan, math.inf, -math.inf]),
)


@settings(max_examples=300, deadline=None)
@given(
    scalars=st.tuples(*[frame_value] * 8),
    cars=st.lists(st.tuples(*[frame_value] * 9, st.booleans()), max_size=14),
    path=st.lists(st.tuples(frame_value, frame_value), max_size=12),
    skip=st.integers(0, 3),
)
def test_frame_kernel_matches_its_source_and_the_numpy_form(
    scalars: tuple[float, ...],
    cars: list[tuple[Any, ...]],
    path: list[tuple[float, float]],
    skip: int,
) -> None:
    names = ("x", "y", "v", "ux", "uy", "ux2", "uy2", "s", "d")
    car = {k: np.array([c[j] for c in cars], dtype=np.float64) for j, k in enumerate(names)}
    car["on_next"] = np.array([c[9] for c in cars], dtype=np.bool_)
    # The path as World keeps it: x values then y values, read from `skip` points on.
    m = len(path)
    values = np.array([p[0] for p in path] + [p[1] for p in path], dtype=np.float64)
    left_x, left_y = values[skip:m].tolist(), values[m + skip :].tolist()
    n_path = max(m - skip, 0)
    cars = tuple(car[k] for k in ("x", "y", "v", "on_next", "ux", "uy", "ux2", "uy2", "s", "d"))
    args = (scalars, cars, values, min(skip, m), m + min(skip, m), n_path)
    with np.errstate(all="ignore"):
        got = frame_wire_kernel(*args)
        want = frame_wire_kernel.py_func(*args)
        v32 = frame_f32_kernel(*args)
        v32_src = frame_f32_kernel.py_func(*args)
        buf, reference = _frame_numbers_numpy(scalars, car, left_x, left_y)
    assert _same(got[0], want[0]) and got[1] == want[1]
    assert _same(v32, v32_src) and _same(v32, buf)
    # DirectTelemetry.build's two branches: the exact values, or the printer's rule.
    numbers = wire_numbers_f32(v32) if got[1] else got[0].tolist()
    assert got[1] == wire_f32_kernel(v32)[2]  # as many inexact values as the wire kernel finds
    assert [type(x) for x in numbers] == [type(x) for x in reference]
    assert _same(tuple(numbers), tuple(reference))


# -- control parsing: _abs_in_range, _round_and_trim ----------------------------------------


def _parse_and_trim_numpy(
    values: list[float], n: int, x: float, y: float
) -> tuple[list[float], int] | None:
    """World.apply_control's parsing and trimming as they were before the kernels."""
    both = parse_control_pair(values)
    if both is None:
        return None
    dist = np.hypot(both[:n] - x, both[n:] - y)
    best = int(dist.argmin())
    start = best + 1 if best != 0 or dist[0] == 0.0 else 0
    kept: list[float] = both.tolist()
    return kept, start


control_value = st.one_of(
    st.floats(min_value=900.0, max_value=1100.0),
    st.floats(min_value=-2e6, max_value=2e6),
    st.sampled_from([0.0, -0.0, 1e-7, 999999.9, 1e6, math.nan, math.inf, 1e40]),
)


@settings(max_examples=400, deadline=None)
@given(
    points=st.lists(st.tuples(control_value, control_value), min_size=1, max_size=30),
    car=st.tuples(st.floats(min_value=900.0, max_value=1100.0), control_value),
)
def test_control_kernels_match_their_source_and_the_numpy_form(
    points: list[tuple[float, float]], car: tuple[float, float]
) -> None:
    n = len(points)
    values = [p[0] for p in points] + [p[1] for p in points]
    x, y = car
    with np.errstate(all="ignore"):
        v = np.array(values, dtype=np.float32).astype(np.float64)
        a, usual = _abs_in_range(v)
        a_src, usual_src = _abs_in_range.py_func(v)
        assert _same(a, a_src) and usual == usual_src
        if usual:
            scale = 10.0 ** (6.0 - np.floor(np.log10(a)))
            out, start = _round_and_trim(v, scale, n, x, y)
            out_src, start_src = _round_and_trim.py_func(v, scale, n, x, y)
            assert _same(out, out_src) and start == start_src
        want = _parse_and_trim_numpy(values, n, x, y)
        got = parse_and_trim(values, n, x, y)  # both warn of values beyond float32
    if want is None:
        assert got is None
    else:
        assert got is not None
        assert got[1] == want[1] and _same(tuple(got[0].tolist()), tuple(want[0]))


# -- the world with the kernels against the world with the earlier forms --------------------


def _reference_world(sim: MockSim) -> None:
    """Make sim's traffic run the numpy/float forms the kernels replaced."""
    tr = sim.world.traffic
    tr._sense_compiled = lambda *args: False  # type: ignore[method-assign]
    tr._plan_arrays = functools.partial(plan_numpy, tr)  # type: ignore[method-assign]
    tr._near = functools.partial(near_numpy, tr)  # type: ignore[method-assign]


def _state(sim: MockSim) -> bytes:
    tr = sim.world.traffic
    rows = [tr.x, tr.y, tr.v, tr.lat, tr.lat_target, tr.desired_mph, tr.safe_accel, tr.f]
    flags = (tr.active.tobytes(), tr.k.tobytes(), repr(sim.world.last_collider).encode())
    return np.stack(rows).tobytes() + b"".join(flags)


@pytest.mark.parametrize(
    ("profile", "n_cars", "start", "tpf", "seed", "ticks"),
    [
        ("udacity", None, "scattered", 1, 0, 1500),
        ("udacity", None, "parked", 3, 1, 1500),
        ("dense", None, "scattered", 3, 2, 1500),
        ("dense", None, "parked", 1, 0, 1500),
        ("udacity", 200, "scattered", 1, 0, 200),
        ("dense", 200, "scattered", 3, 1, 200),
    ],
)
def test_world_with_kernels_matches_the_earlier_forms(
    profile: str, n_cars: int | None, start: str, tpf: int, seed: int, ticks: int
) -> None:
    sims = [MockSim(MAP_PATH, profile, seed, n_cars=n_cars, start=start) for _ in range(2)]
    _reference_world(sims[1])
    keeper = LaneKeeper(sims[0].track)
    consumed = 0
    while sims[0].ticks < ticks:
        x, y = keeper.points(consumed)
        for sim in sims:
            sim.apply_control(x, y)
        for _ in range(tpf):
            for sim in sims:
                sim.advance(1)
            assert _state(sims[0]) == _state(sims[1]), sims[0].ticks
        consumed += tpf
    assert sims[0].world.traffic.active.any()
