"""The lane-keeping frame's compiled kernels (numba) give the bits of their sources and of the
numpy forms they replaced.

Two kinds of check, both exact (bytes): each `@numba.njit` kernel against `kernel.py_func`,
its own source run by the interpreter (over arbitrary inputs, edge cases included), and each
product wrapper against the earlier plain implementation, kept here as the reference: the
numpy path placement (linspace, spline, diff, hypot, cumsum, interp), the numpy `to_xy`, and
the Python `build_scene`. The lap fingerprint (scripts/lap_fingerprint.py) relies on them.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.frame_kernels import (
    _interval,
    interp_into,
    on_road_rows,
    path_kernel,
    plan_d_into,
    project_kernel,
    project_point,
    scene_kernel,
    scene_rows,
    xy_into,
    xy_kernel,
)
from planner.lateral import LateralPlan
from planner.messages import Telemetry
from planner.scene import (
    _ROAD_D_MAX_M,
    _ROAD_D_MIN_M,
    LANE_COUNT,
    LANE_WIDTH_M,
    MPH_TO_MPS,
    SceneCar,
    _scene_cars,
    build_scene,
)
from planner.sent_path import PointState
from planner.track import Track
from planner.trajectory import GRID_MARGIN, GRID_STEP_M, extend_path
from tests.conftest import REAL_MAP_PATH

# ---- references: the numpy / Python forms the kernels replaced -----------------------------

_RAMP = np.arange(512, dtype=np.float64)


def _linspace(stop: float, num: int) -> np.ndarray:
    """np.linspace(0.0, stop, num) for stop > 0, num >= 2, as the earlier trajectory did."""
    if num > len(_RAMP):
        return np.linspace(0.0, stop, num)
    grid = _RAMP[:num] * (stop / (num - 1))
    grid[-1] = stop
    return grid


@given(stop=st.floats(1.0, 200.0), num=st.integers(2, 600))
def test_reference_grid_is_numpys_linspace(stop: float, num: int) -> None:
    """The earlier grid (and the kernel's i * step, the last one exactly stop) is linspace."""
    assert _linspace(stop, num).tobytes() == np.linspace(0.0, stop, num).tobytes()
    step = stop / (num - 1)
    grid = [i * step for i in range(num - 1)] + [stop]
    assert np.array(grid).tobytes() == np.linspace(0.0, stop, num).tobytes()


def _gather(track: Track, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-point coefficient rows (14, n) and local parameter t (the earlier Track._gather)."""
    u = np.mod(s, track.max_s) / track.knot_spacing_m
    i = np.minimum(u.astype(np.int64), track._rows.shape[1] - 1)
    return track._rows[:, i], u - i


def _reference_xy(track: Track, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The earlier Track._xy in numpy (component by component on 1-D arrays)."""
    (x0, y0, x1, y1, x2, y2, x3, y3, x2b, y2b, x3c, y3c, _, _), t = _gather(track, s)
    px = ((x3 * t + x2) * t + x1) * t + x0
    py = ((y3 * t + y2) * t + y1) * t + y0
    tx = (x3c * t + x2b) * t + x1
    ty = (y3c * t + y2b) * t + y1
    norm = np.hypot(tx, ty)
    return px + d * ty / norm, py - d * tx / norm


def _reference_project_checked(
    track: Track, px: np.ndarray, py: np.ndarray, s: np.ndarray, iterations: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The earlier Track._project_checked in numpy (component by component on 1-D arrays)."""
    h = track.knot_spacing_m
    hh = h * h
    for _ in range(iterations):
        (x0, y0, x1, y1, x2, y2, x3, y3, x2b, y2b, x3c, y3c, x3e, y3e), t = _gather(track, s)
        rx = ((x3 * t + x2) * t + x1) * t + x0 - px
        ry = ((y3 * t + y2) * t + y1) * t + y0 - py
        c1x = ((x3c * t + x2b) * t + x1) / h
        c1y = ((y3c * t + y2b) * t + y1) / h
        c2x = (x3e * t + x2b) / hh
        c2y = (y3e * t + y2b) / hh
        f = rx * c1x + ry * c1y
        fp = (c1x * c1x + c1y * c1y) + (rx * c2x + ry * c2y)
        step = f / np.where(fp > 0.1, fp, 0.1)
        s = s - np.minimum(np.maximum(step, -h), h)
    (x0, y0, x1, y1, x2, y2, x3, y3, x2b, y2b, x3c, y3c, _, _), t = _gather(track, s)
    rx = px - (((x3 * t + x2) * t + x1) * t + x0)
    ry = py - (((y3 * t + y2) * t + y1) * t + y0)
    tx = (x3c * t + x2b) * t + x1
    ty = (y3c * t + y2b) * t + y1
    norm = np.hypot(tx, ty)
    d = (rx * ty - ry * tx) / norm
    along = np.abs(rx * tx + ry * ty) / norm
    ok = (along < 1e-5) & (np.abs(d) < 60.0)
    return np.mod(s, track.max_s), d, ok


def _reference_place_points(
    track: Track, plan: LateralPlan, anchor: PointState, dist_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The earlier planner/trajectory.py `place_points`: (s, d, x, y) of the new points."""
    span = float(dist_m[-1]) * GRID_MARGIN + 1.0
    s_grid = anchor.s + _linspace(span, max(8, int(span / GRID_STEP_M) + 2))
    xg, yg = _reference_xy(track, s_grid, plan.d(s_grid))
    xg[0] = anchor.x
    yg[0] = anchor.y
    cum = np.empty(len(s_grid))
    cum[0] = 0.0
    np.cumsum(np.hypot(xg[1:] - xg[:-1], yg[1:] - yg[:-1]), out=cum[1:])
    s_new = np.interp(dist_m, cum, s_grid)
    d_new = plan.d(s_new)
    x_new, y_new = _reference_xy(track, s_new, d_new)
    return s_new, d_new, x_new, y_new


def _reference_scene_numbers(
    telemetry: Telemetry, track: Track, range_m: float
) -> tuple[float, float, list[tuple[object, ...]]]:
    """The earlier planner/scene.py `build_scene` loop: (ego s, ego d, car fields)."""
    rows = [r for r in telemetry.sensor_fusion if 0.0 <= r[6] <= 16.0]
    _, xs, ys, vxs, vys, sim_s, _ = zip(*rows, strict=True) if rows else ((),) * 7
    s_list, d_list = track.to_frenet_lists(
        (telemetry.x_m, *xs), (telemetry.y_m, *ys), (telemetry.s_m, *sim_s)
    )
    ego_s = s_list[0]
    ego_speed = telemetry.speed_mph * MPH_TO_MPS
    cars: list[tuple[object, ...]] = []
    if rows:
        length = track.max_s
        half = 0.5 * length
        speeds = np.hypot(np.array(vxs), np.array(vys)).tolist()
        for k, row in enumerate(rows):
            d = d_list[k + 1]
            s = s_list[k + 1]
            gap = (s - ego_s + half) % length - half
            if not (_ROAD_D_MIN_M <= d <= _ROAD_D_MAX_M) or abs(gap) > range_m:
                continue
            lane = min(LANE_COUNT - 1, max(0, int(d // LANE_WIDTH_M)))
            speed = speeds[k]
            cars.append((int(row[0]), lane, s, d, gap, speed, speed - ego_speed))
    return ego_s, d_list[0], cars


# ---- helpers --------------------------------------------------------------------------------


def _same(a: object, b: object) -> bool:
    """Exactly equal: arrays by dtype, shape and bytes, floats by their bits, tuples itemwise."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        return (
            a_arr.dtype == b_arr.dtype
            and a_arr.shape == b_arr.shape
            and a_arr.tobytes() == b_arr.tobytes()
        )
    if isinstance(a, bool | np.bool_) or isinstance(b, bool | np.bool_):
        return bool(a) == bool(b)
    if isinstance(a, int) and isinstance(b, int):
        return a == b
    return np.float64(a).tobytes() == np.float64(b).tobytes()  # type: ignore[arg-type]


_REAL_TRACKS: dict[Path, Track] = {}


def _track(generated: Track, real: bool) -> Track:
    if not (real and REAL_MAP_PATH.is_file()):
        return generated
    if REAL_MAP_PATH not in _REAL_TRACKS:
        _REAL_TRACKS[REAL_MAP_PATH] = Track.from_csv(REAL_MAP_PATH)
    return _REAL_TRACKS[REAL_MAP_PATH]


def _plan(kind: int, rng: np.random.Generator, s0: float) -> LateralPlan:
    """A hold, a change under way, or a change already done (by the anchor's s)."""
    if kind == 0:
        return LateralPlan.hold(float(rng.uniform(0.0, 12.0)), s0)
    start = s0 - (float(rng.uniform(100.0, 200.0)) if kind == 2 else float(rng.uniform(0, 30)))
    return LateralPlan.between(
        start,
        float(rng.uniform(0.0, 12.0)),
        float(rng.normal(0.0, 0.05)),
        float(rng.normal(0.0, 0.01)),
        start + float(rng.uniform(1.0, 80.0)),
        float(rng.uniform(0.0, 12.0)),
    )


def _distances(rng: np.random.Generator, n: int, shape: str) -> np.ndarray:
    if shape == "driving":  # increasing, as the speed profile drives
        return np.cumsum(rng.uniform(0.0, 0.6, n))
    if shape == "stopped":  # at rest: flat runs, zeros
        return np.cumsum(np.where(rng.random(n) < 0.6, 0.0, rng.uniform(0.0, 0.05, n)))
    return rng.uniform(-5.0, 40.0, n)  # arbitrary order, outside the grid too


# ---- the spline kernels ---------------------------------------------------------------------


finite_s = st.floats(min_value=-3e4, max_value=3e4, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(0, 80), real=st.booleans())
def test_xy_kernel_matches_its_source_and_numpy(
    generated_track: Track, seed: int, n: int, real: bool
) -> None:
    track = _track(generated_track, real)
    rng = np.random.default_rng(seed)
    s = rng.uniform(-2.0 * track.max_s, 3.0 * track.max_s, n)  # unwrapped s, negative too
    d = rng.uniform(-30.0, 70.0, n)
    args = (track.kernel_rows, track.knot_spacing_m, track.max_s, s, d)
    got = xy_kernel(*args)
    assert _same(got, xy_kernel.py_func(*args))
    assert _same((got[0], got[1]), _reference_xy(track, s, d))
    assert _same(track.to_xy(s, d), (got[0], got[1]))  # the product's call
    assert _same(track.to_xy(s.tolist(), d.tolist()), (got[0], got[1]))  # the general form
    strided = (np.repeat(s, 2)[::2], np.repeat(d, 2)[::2])  # views, not contiguous
    assert _same(track.to_xy(*strided), (got[0], got[1]))
    x, y = np.full(n + 3, 7.0), np.full(n + 3, 7.0)
    xy_into(*args, x, y, 2)  # the helper's offset
    assert _same((x[2 : n + 2], y[2 : n + 2]), (got[0], got[1])) and x[0] == y[-1] == 7.0


def test_kernels_reject_a_non_finite_s(generated_track: Track) -> None:
    track = generated_track
    args = (track.kernel_rows.shape[0], track.knot_spacing_m, track.max_s)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="not finite"):
            _interval(*args, bad)
        with pytest.raises(ValueError, match="not finite"):
            track.to_xy(np.array([1.0, bad]), np.array([2.0, 2.0]))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(0, 50),
    guess_error_m=st.sampled_from([0.0, 0.5, 3.0, 30.0, 3000.0]),
    iterations=st.sampled_from([0, 1, 2, 3]),
    real=st.booleans(),
)
def test_projection_kernel_matches_its_source_and_numpy(
    generated_track: Track, seed: int, n: int, guess_error_m: float, iterations: int, real: bool
) -> None:
    """s, d and the convergence flag, also where Newton does not converge (far guesses, points
    far off the road, guesses across the start/finish line); on the real map too."""
    track = _track(generated_track, real)
    rng = np.random.default_rng(seed)
    s = rng.uniform(-50.0, track.max_s + 50.0, n)
    d = rng.uniform(-80.0, 80.0, n)
    x, y = track.to_xy(s, d)
    guess = s + rng.normal(0.0, guess_error_m, n)
    args = (track.kernel_rows, track.knot_spacing_m, track.max_s, x, y, guess, iterations)
    got = project_kernel(*args)
    assert _same(got, project_kernel.py_func(*args))
    assert _same(got, _reference_project_checked(track, x, y, guess, iterations))
    assert _same(got, track._project_checked(x, y, guess, iterations))
    for i in range(min(n, 3)):
        one = project_point(*args[:3], float(x[i]), float(y[i]), float(guess[i]), iterations)
        assert _same(one, (got[0][i], got[1][i], got[2][i]))
    # The scene's general form: lists, non-converged points redone from the nearest sample.
    s_list, d_list = track.to_frenet_lists(x.tolist(), y.tolist(), guess.tolist())
    s_arr, d_arr = track.to_frenet(x, y, guess)
    assert _same((np.array(s_list), np.array(d_list)), (s_arr, d_arr))
    assert len(s_list) == n


@settings(max_examples=100, deadline=None)
@given(s=finite_s, d=st.floats(-20.0, 32.0), x=st.floats(-1e4, 1e4), y=st.floats(-1e4, 1e4))
def test_map_mismatch_is_the_general_to_xy(
    generated_track: Track, s: float, d: float, x: float, y: float
) -> None:
    track = generated_track
    mx, my = track.to_xy(s, d)  # the general form (scalars broadcast)
    assert _same(track.mismatch_m(x, y, s, d), float(np.hypot(mx[0] - x, my[0] - y)))


# ---- the lateral plan and the path block ----------------------------------------------------


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(0, 60),
    kind=st.integers(0, 2),
    spread_m=st.sampled_from([1.0, 50.0, 400.0]),
)
def test_plan_d_source_is_the_plan(seed: int, n: int, kind: int, spread_m: float) -> None:
    rng = np.random.default_rng(seed)
    s0 = float(rng.uniform(-100.0, 20000.0))
    plan = _plan(kind, rng, s0)
    s = s0 + rng.uniform(-spread_m, spread_m, n)
    got = np.full(n, 9.0)
    plan_d_into(plan.kernel_params, s, got)  # the source (compiled: in the path block test)
    assert _same(got, plan.d(s))


def test_plan_kernel_params_are_the_plan() -> None:
    plan = LateralPlan.between(10.0, 2.0, 0.01, 0.001, 60.0, 6.0)
    p = plan.kernel_params.tolist()
    assert p[:4] == [plan.s0_m, plan.s1_m, plan.d_end_m, float(plan.d(np.array([70.0]))[0])]
    assert tuple(p[4:]) == plan.coef
    assert LateralPlan.hold(6.0, 5.0) == LateralPlan.hold(6.0, 5.0)  # not part of equality


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.one_of(st.integers(1, 60), st.just(44)),  # 44: a frame's new points
    keep=st.integers(0, 8),
    kind=st.integers(0, 2),
    shape=st.sampled_from(["driving", "stopped", "arbitrary"]),
    real=st.booleans(),
)
def test_path_block_matches_its_source_and_the_numpy_placement(
    generated_track: Track, seed: int, n: int, keep: int, kind: int, shape: str, real: bool
) -> None:
    track = _track(generated_track, real)
    rng = np.random.default_rng(seed)
    # Unwrapped s: the anchor may be laps on, or just before the start/finish line.
    s_anchor = float(rng.choice([rng.uniform(0.0, 3.0 * track.max_s), track.max_s - 3.0]))
    plan = _plan(kind, rng, s_anchor)
    x_a, y_a = track.to_xy(np.array([s_anchor + rng.normal(0, 0.01)]), np.array([6.0]))
    anchor = PointState(float(x_a[0]), float(y_a[0]), s_anchor, 6.0, 20.0, 0.0)
    dist = _distances(rng, n, shape)
    v = rng.uniform(0.0, 25.0, n)
    a = rng.uniform(-8.0, 3.0, n)
    remaining = rng.normal(0.0, 100.0, (6, keep + 5))
    kept = remaining[:, :keep]  # a view, as the controller passes it
    block = extend_path(track, plan, anchor, kept, v, a, dist)
    args = (
        track.kernel_rows,
        track.knot_spacing_m,
        track.max_s,
        plan.kernel_params,
        np.array((anchor.s, anchor.x, anchor.y)),
        np.ascontiguousarray(kept),
        v,
        a,
        dist,
        np.array((GRID_MARGIN, GRID_STEP_M)),
    )
    assert _same(block, path_kernel.py_func(*args))
    s_new, d_new, x_new, y_new = _reference_place_points(track, plan, anchor, dist)
    want = np.concatenate((kept, np.array((x_new, y_new, s_new, d_new, v, a))), axis=1)
    assert _same(block, want)


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(0, 50),
    m=st.integers(2, 60),  # numpy special-cases one point; the grid has 8 or more
    flat_runs=st.booleans(),
    infinite=st.booleans(),
)
def test_interp_source_is_numpys_interp(
    seed: int, n: int, m: int, flat_runs: bool, infinite: bool
) -> None:
    """Any x (NaN, outside, on a grid point), non-decreasing xp with repeats, any fp (with
    infinities: numpy's NaN fall-backs)."""
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.0, 2.0, m)
    if flat_runs:
        steps[rng.random(m) < 0.4] = 0.0
    xp = np.cumsum(steps) - 3.0
    fp = rng.normal(0.0, 50.0, m)
    if infinite:
        fp[rng.random(m) < 0.5] = math.inf
        fp[rng.random(m) < 0.2] = -math.inf
    x = np.concatenate((rng.uniform(-6.0, xp[-1] + 3.0, n), xp[: n // 4], [math.nan] * (n % 3)))
    got = np.full(len(x), 9.0)
    with np.errstate(invalid="ignore"):  # inf - inf, on both sides
        interp_into(x, xp, fp, got)  # the source (compiled: in the path block test)
        want = np.interp(x, xp, fp)
    assert _same(got, want)


def test_path_block_of_no_new_points_is_the_kept_points(generated_track: Track) -> None:
    track = generated_track
    plan = LateralPlan.hold(6.0, 100.0)
    anchor = PointState(0.0, 0.0, 100.0, 6.0, 0.0, 0.0)
    kept = np.arange(12.0).reshape(6, 2)
    empty = np.empty(0)
    block = extend_path(track, plan, anchor, kept, empty, empty, empty)
    assert _same(block, kept.copy())
    with pytest.raises(ValueError, match="not finite"):
        extend_path(track, plan, anchor, kept, np.ones(1), np.ones(1), np.array([math.nan]))


# ---- the scene ------------------------------------------------------------------------------


def _telemetry(track: Track, rng: np.random.Generator, n_cars: int, glitch: bool) -> Telemetry:
    """A frame with cars around the ego: on the road, parked (sim d far negative), off our
    carriageway, far along the road, some with a simulator s metres (or, with `glitch`,
    kilometres) off ours, so that Newton from it does not converge."""
    s_ego = float(rng.uniform(0.0, track.max_s))
    d_ego = float(rng.uniform(0.0, 12.0))
    ex, ey = track.to_xy(np.array([s_ego]), np.array([d_ego]))
    rows = []
    for i in range(n_cars):
        s = (s_ego + float(rng.normal(0.0, 150.0))) % track.max_s
        d = float(rng.choice([rng.uniform(-2.0, 14.0), rng.uniform(13.0, 40.0)]))
        x, y = track.to_xy(np.array([s]), np.array([d]))
        sim_s = s + float(rng.normal(0.0, 1.0))
        if glitch and rng.random() < 0.3:
            sim_s = (s + 2000.0) % track.max_s
        sim_d = -280.0 if rng.random() < 0.1 else d
        vx, vy = rng.normal(0.0, 15.0, 2).tolist()
        rows.append([float(10 + 3 * i), float(x[0]), float(y[0]), vx, vy, sim_s, sim_d])
    obj = {
        "x": float(ex[0]),
        "y": float(ey[0]),
        "yaw": 0.0,
        "speed": float(rng.uniform(0.0, 50.0)),
        "s": (s_ego + 2000.0) % track.max_s if glitch and rng.random() < 0.3 else s_ego,
        "d": d_ego,
        "previous_path_x": [],
        "previous_path_y": [],
        "end_path_s": 0.0,
        "end_path_d": 0.0,
        "sensor_fusion": rows,
    }
    return Telemetry.model_validate(obj)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n_cars=st.integers(0, 30),
    glitch=st.booleans(),
    range_m=st.sampled_from([50.0, 200.0]),
    real=st.booleans(),
)
def test_scene_matches_the_python_scene(
    generated_track: Track, seed: int, n_cars: int, glitch: bool, range_m: float, real: bool
) -> None:
    track = _track(generated_track, real)
    rng = np.random.default_rng(seed)
    t = _telemetry(track, rng, n_cars, glitch)
    scene = build_scene(t, track, target_lane=2, lane_change_active=True, range_m=range_m)
    ego_s, ego_d, cars = _reference_scene_numbers(t, track, range_m)
    assert _same((scene.ego_s_m, scene.ego_d_m), (ego_s, ego_d))
    got = [dataclasses.astuple(c) for c in scene.cars]
    assert len(got) == len(cars)
    for g, w in zip(got, cars, strict=True):
        assert [type(v) for v in g] == [type(v) for v in w]
        assert _same(g, w)
    assert scene.target_lane == 2 and scene.lane_change_active
    # The kernels themselves against their sources.
    flat = np.array([v for row in t.sensor_fusion for v in row], dtype=np.float64)
    ego = np.array((t.x_m, t.y_m, t.s_m, t.speed_mph * MPH_TO_MPS))
    road = np.array((_ROAD_D_MIN_M, _ROAD_D_MAX_M, range_m, LANE_WIDTH_M, LANE_COUNT))
    args = (track.kernel_rows, track.knot_spacing_m, track.max_s, ego, flat, road)
    assert _same(scene_kernel(*args), scene_kernel.py_func(*args))
    kept = on_road_rows(flat)
    s = rng.uniform(-2.0 * track.max_s, 2.0 * track.max_s, len(kept) + 1)
    d = rng.uniform(-3.0, 15.0, len(kept) + 1)
    rows_args = (flat, kept, s, d, 12.5, track.max_s, road)
    assert _same(_scene_rows_compiled(*rows_args), scene_rows(*rows_args))


# scene_rows compiled on its own (in the product it is compiled into scene_kernel only).
_scene_rows_compiled = numba.njit(cache=False)(scene_rows)


def test_scene_cars_are_ordinary_frozen_scene_cars() -> None:
    rows = [[7.0, 2.0, 100.5, 9.75, -12.0, 20.0, -2.5], [11.0, 0.0, 3.0, 1.0, 5.0, 0.0, -22.5]]
    cars = _scene_cars(rows)
    want = (
        SceneCar(7, 2, 100.5, 9.75, -12.0, 20.0, -2.5),
        SceneCar(11, 0, 3.0, 1.0, 5.0, 0.0, -22.5),
    )
    assert cars == want and hash(cars) == hash(want)
    assert [type(c.id) for c in cars] == [int, int] and [type(c.lane) for c in cars] == [int, int]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cars[0].gap_m = 1.0  # type: ignore[misc]
    assert repr(cars[1]) == repr(want[1])
