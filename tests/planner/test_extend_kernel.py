"""A frame's new points in one compiled call (planner/extend_kernel.py) give the bits of the two
wrappers they replaced: `speed_profile` then `extend_path`.

Exact (bytes) checks: the kernel against its own source run by the interpreter, `extend_block`
against the earlier pair (kept here as the reference) over arbitrary inputs, the controller's
path against that pair frame by frame over closed-loop laps, `speed_profile` against its
earlier wrapper, and the spline interval's modulo shortcut against the modulo. The lap
fingerprint (scripts/lap_fingerprint.py) relies on them.
"""

from __future__ import annotations

import itertools
import math
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.rollout import make_controller
from agent.sim_telemetry import sim_telemetry
from mock_sim.api import MockSim
from planner.config import PlannerConfig
from planner.extend_kernel import _callee_stamp, extend_block, extend_constants, extend_kernel
from planner.frame_kernels import _interval
from planner.lane_controller import DT_S, LaneChangeController
from planner.lateral import LateralPlan
from planner.manoeuvre import in_straddle_band
from planner.map_tables import MapTables, map_tables
from planner.messages import Telemetry
from planner.sent_path import PointState, SentPath, matches, search_match
from planner.speed import _profile_kernel, braking_floor, speed_profile
from planner.track import Track
from planner.trajectory import extend_path
from tests.conftest import REAL_MAP_PATH

FloatArray = np.ndarray


def _same(a: FloatArray, b: FloatArray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


# ---- references: the wrappers the kernel replaced -------------------------------------------


def _braking_floor(a_n: float, budget_sq: float, max_decel: float, comfort: float) -> float:
    """speed.py's braking floor as it was: Python's max and min."""
    return -max(comfort, min(max_decel, math.sqrt(max(budget_sq - a_n * a_n, 0.0))))


def _reference_speed_profile(
    v0: float,
    a0: float,
    n: int,
    leaders: Sequence[tuple[float, float]],
    v_cap: float,
    config: PlannerConfig,
    path_curvature_per_m: float = 0.0,
    close_follower: bool = False,
    step_s: float = DT_S,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """speed_profile as it was before its constants moved into `profile_constants` (and its
    braking floor was Python's max and min)."""
    leaders = list(leaders)
    gaps_m = np.array([gap for gap, _ in leaders], dtype=np.float64)
    leader_speeds_mps = np.array([v_l for _, v_l in leaders], dtype=np.float64)
    a_max = config.max_accel_mps2
    budget_sq = config.accel_budget_mps2**2
    noise = config.accel_noise_mps2
    a_min = _braking_floor(
        v0 * v0 * path_curvature_per_m + noise,
        budget_sq,
        config.max_decel_mps2,
        config.comfort_decel_mps2,
    )
    result: tuple[FloatArray, FloatArray, FloatArray] = _profile_kernel(
        float(v0),
        float(a0),
        max(int(n), 0),
        gaps_m,
        leader_speeds_mps,
        float(v_cap),
        float(path_curvature_per_m),
        bool(close_follower),
        float(step_s),
        a_min,
        config.speed_gain_per_s,
        a_max,
        budget_sq,
        noise,
        config.max_decel_mps2,
        config.comfort_decel_mps2,
        config.min_gap_m,
        config.time_gap_s,
        1.0 / (2.0 * math.sqrt(a_max * config.comfort_decel_mps2)),
        config.car_length_m,
        config.max_jerk_mps3 * step_s,
        config.emergency_jerk_mps3 * step_s,
    )
    return result


def _reference_block(
    track: Track,
    plan: LateralPlan,
    anchor: PointState,
    kept: FloatArray,
    n_new: int,
    leaders: Sequence[tuple[float, float]],
    v_cap: float,
    kappa: float,
    close: bool,
    config: PlannerConfig,
) -> FloatArray:
    """LaneChangeController._extend's block as it was: speed_profile, then extend_path."""
    v, a, dist = _reference_speed_profile(
        anchor.v, anchor.a, n_new, leaders, v_cap, config, kappa, close
    )
    block: FloatArray = extend_path(track, plan, anchor, kept, v, a, dist)
    return block


def _reference_extend(c: LaneChangeController) -> FloatArray:
    """The block the earlier `_extend` would send from the controller's state now (the same
    calls, nothing changed)."""
    cfg = c.config
    anchor, keep = c._anchor()
    leaders = c._leaders(anchor.s, keep * DT_S)
    kappa, v_cap = c._path_limits(c._plan, anchor)
    close = c._close_follower()
    kept = c._remaining.block[:, :keep]
    n_new = cfg.horizon_points - keep
    return _reference_block(
        c.track, c._plan, anchor, kept, n_new, leaders, v_cap, kappa, close, cfg
    )


# ---- arbitrary inputs -----------------------------------------------------------------------

_TRACKS: dict[Path, Track] = {}


def _track(generated: Track, real: bool) -> Track:
    if not (real and REAL_MAP_PATH.is_file()):
        return generated
    if REAL_MAP_PATH not in _TRACKS:
        _TRACKS[REAL_MAP_PATH] = Track.from_csv(REAL_MAP_PATH)
    return _TRACKS[REAL_MAP_PATH]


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


speed = st.floats(min_value=0.0, max_value=30.0, allow_nan=False)
leader = st.tuples(st.floats(min_value=-10.0, max_value=150.0), speed)
case = {
    "seed": st.integers(0, 2**31),
    "v0": speed,
    "a0": st.floats(min_value=-10.0, max_value=4.0),
    "n": st.one_of(st.integers(-2, 60), st.just(44)),  # 44: a frame's new points
    "keep": st.integers(0, 8),
    "leaders": st.lists(leader, max_size=4),
    "v_cap": speed,
    "kappa": st.one_of(st.just(0.0), st.floats(min_value=0.0, max_value=0.1)),
    "close": st.booleans(),
    "kind": st.integers(0, 2),
    "real": st.booleans(),
}


def _inputs(
    generated_track: Track, seed: int, keep: int, kind: int, real: bool, v0: float, a0: float
) -> tuple[Track, LateralPlan, PointState, FloatArray]:
    track = _track(generated_track, real)
    rng = np.random.default_rng(seed)
    # Unwrapped s: the anchor may be laps on, or just before the start/finish line.
    s_anchor = float(rng.choice([rng.uniform(0.0, 3.0 * track.max_s), track.max_s - 3.0]))
    plan = _plan(kind, rng, s_anchor)
    x_a, y_a = track.to_xy(np.array([s_anchor + rng.normal(0, 0.01)]), np.array([6.0]))
    anchor = PointState(float(x_a[0]), float(y_a[0]), s_anchor, 6.0, v0, a0)
    remaining = rng.normal(0.0, 100.0, (6, keep + 5))
    return track, plan, anchor, remaining[:, :keep]  # a view, as the controller passes it


@settings(max_examples=200, deadline=None)
@given(**case)
def test_extend_block_is_the_speed_profile_then_the_path_block(
    generated_track: Track,
    seed: int,
    v0: float,
    a0: float,
    n: int,
    keep: int,
    leaders: list[tuple[float, float]],
    v_cap: float,
    kappa: float,
    close: bool,
    kind: int,
    real: bool,
) -> None:
    config = PlannerConfig()
    track, plan, anchor, kept = _inputs(generated_track, seed, keep, kind, real, v0, a0)
    numbers = extend_constants(config)
    got = extend_block(track, plan, anchor, kept, n, leaders, v_cap, kappa, close, numbers)
    want = _reference_block(track, plan, anchor, kept, n, leaders, v_cap, kappa, close, config)
    assert _same(got, want)
    # The compiled kernel and its own source, run by the interpreter (which calls the compiled
    # speed and path kernels as their files now are: a stale cache of this one shows here).
    args = (
        track.kernel_rows,
        track.knot_spacing_m,
        track.max_s,
        plan.kernel_params,
        np.ascontiguousarray(kept),
        anchor.s,
        anchor.x,
        anchor.y,
        anchor.v,
        anchor.a,
        max(n, 0),
        np.array(leaders, dtype=np.float64) if leaders else np.empty((0, 2)),
        v_cap,
        kappa,
        close,
        numbers,
    )
    assert _same(got, extend_kernel.py_func(*args))


@settings(max_examples=100, deadline=None)
@given(
    v0=speed,
    a0=st.floats(min_value=-10.0, max_value=4.0),
    n=st.integers(min_value=-2, max_value=120),
    leaders=st.lists(leader, max_size=4),
    v_cap=speed,
    kappa=st.one_of(st.just(0.0), st.floats(min_value=0.0, max_value=0.1)),
    close=st.booleans(),
    step_s=st.sampled_from([0.02, 0.1, 0.25]),
)
def test_speed_profile_is_its_earlier_wrapper(
    v0: float,
    a0: float,
    n: int,
    leaders: list[tuple[float, float]],
    v_cap: float,
    kappa: float,
    close: bool,
    step_s: float,
) -> None:
    """The predictions' speed_profile, now with `profile_constants`: the same bits."""
    config = PlannerConfig(max_jerk_mps3=2.5, time_gap_s=0.8)  # not only the defaults
    got = speed_profile(v0, a0, n, leaders, v_cap, config, kappa, close, step_s)
    want = _reference_speed_profile(v0, a0, n, leaders, v_cap, config, kappa, close, step_s)
    assert all(_same(x, y) for x, y in zip(got, want, strict=True))


def test_extend_block_raises_as_the_path_block_does_on_a_non_finite_distance(
    generated_track: Track,
) -> None:
    track = generated_track
    plan = LateralPlan.hold(6.0, 100.0)
    x, y = track.to_xy(np.array([100.0]), np.array([6.0]))
    anchor = PointState(float(x[0]), float(y[0]), 100.0, 6.0, math.inf, 0.0)
    numbers = extend_constants(PlannerConfig())
    with pytest.raises(ValueError, match="not finite"):
        extend_block(track, plan, anchor, np.zeros((6, 0)), 5, [], math.inf, 0.0, False, numbers)


def test_extend_kernel_keys_its_cache_on_its_callees_files() -> None:
    """numba keys a cached kernel on its closure: the callees' stamp is there."""
    closure = extend_kernel.py_func.__closure__
    assert closure is not None
    assert [cell.cell_contents for cell in closure] == [_callee_stamp()]


@pytest.mark.parametrize(
    "s",
    [
        0.0,
        -0.0,
        5e-324,
        1e-9,
        0.5,
        123.456,
        -1e-9,
        -7.0,
        "max",
        "below_max",
        "above_max",
        "laps_on",
        math.nan,
        math.inf,
        -math.inf,
    ],
)
def test_spline_interval_is_the_floor_modulo(generated_track: Track, s: float | str) -> None:
    """`_interval` skips the modulo inside (0, max_s): the same (k, t) as with it."""
    max_s = generated_track.max_s
    n_rows = generated_track.kernel_rows.shape[0]
    h = generated_track.knot_spacing_m
    value = {
        "max": max_s,
        "below_max": math.nextafter(max_s, 0.0),
        "above_max": math.nextafter(max_s, math.inf),
        "laps_on": 2.5 * max_s,
    }.get(s, s)  # type: ignore[call-overload]
    assert isinstance(value, float)

    def with_modulo(x: float) -> tuple[int, float]:
        u = (x % max_s) / h
        if not u >= 0.0:
            raise ValueError("spline parameter is not finite")
        k = min(int(u), n_rows - 1)
        return k, u - k

    if not math.isfinite(value):
        with pytest.raises(ValueError):
            _interval(n_rows, h, max_s, value)
        return
    k, t = _interval(n_rows, h, max_s, value)
    k_want, t_want = with_modulo(value)
    assert k == k_want and np.float64(t).tobytes() == np.float64(t_want).tobytes()


# ---- closed loop ----------------------------------------------------------------------------


def _checked_lap(
    policy: str, map_path: Path | None, traffic: str, seed: int, ticks: int, frames: int
) -> int:
    """Drive `frames` frames; at every plan, the earlier `_extend`'s block from the same state
    must be the block sent. Returns the frames checked, every frame that was not held."""
    controller = make_controller(policy, map_path, seed)
    original = controller._extend
    checked = 0

    def extend() -> Any:
        nonlocal checked
        want = _reference_extend(controller)
        control = original()
        sent = controller._sent
        assert sent is not None
        assert _same(sent.block, want)
        assert control.next_x == tuple(want[0].tolist())
        assert control.next_y == tuple(want[1].tolist())
        checked += 1
        return control

    controller._extend = extend  # type: ignore[method-assign]
    sim = MockSim(map_path, traffic, seed)
    sim.reset(seed)
    for _ in range(frames):
        control = controller.on_telemetry(sim_telemetry(sim))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks)
    assert checked == frames - controller.stats.held_frames
    return checked


@pytest.mark.parametrize(
    ("policy", "real", "traffic", "seed", "ticks"),
    [
        ("rule-based", False, "udacity", 0, 1),
        ("random", False, "dense", 3, 1),
        ("random", True, "udacity", 5, 3),
        ("adversarial", True, "dense", 7, 3),
    ],
)
def test_the_controllers_path_is_the_earlier_extend_over_a_lap(
    policy: str, real: bool, traffic: str, seed: int, ticks: int
) -> None:
    if real and not REAL_MAP_PATH.is_file():
        pytest.skip(f"real map not found at {REAL_MAP_PATH}")
    map_path = REAL_MAP_PATH if real else None
    frames = 600
    # At 1 tick a frame, lane keeping is held on two frames in three (planner/config.py).
    planned = frames if ticks > 1 else frames // 4
    assert _checked_lap(policy, map_path, traffic, seed, ticks, frames) >= planned


# ---- the sync with the consumed points --------------------------------------------------


def _reference_sync(c: LaneChangeController, t: Telemetry) -> None:
    """LaneChangeController._sync as it was before its usual-frame shortcut."""
    sent = c._sent
    n_prev = len(t.previous_path_x)
    if sent is None:
        c._reset(t)
        return
    n = len(sent)
    consumed = n - n_prev
    if not matches(sent, consumed, t):
        consumed = search_match(sent, t)
    if consumed < 0:
        c._reset(t)
        return
    c.sim_time_s += consumed * DT_S
    c._driven_since_plan += consumed
    monitor_d = c._tables.monitor_d
    used = max(consumed, 0)
    s_used, d_used = sent.block[2:4, :used].tolist()
    for s, d in zip(s_used, d_used, strict=True):
        inside = in_straddle_band(monitor_d(s, d))
        c._straddle_steps = c._straddle_steps + 1 if inside else 0
    if n_prev == 0:
        car = n - 2 if n >= 2 else n - 1
        c._remaining = SentPath.empty()
    else:
        car = consumed - 1
        c._remaining = sent.tail(consumed)
    if car >= 0:
        c._car = sent.point(car)


def _sync_state(c: LaneChangeController) -> tuple[Any, ...]:
    car = c._car
    return (
        c.sim_time_s,
        c._driven_since_plan,
        c._straddle_steps,
        c.stats.resets,
        np.array((car.x, car.y, car.s, car.d, car.v, car.a)).tobytes(),
        c._remaining.block.shape,
        np.ascontiguousarray(c._remaining.block).tobytes(),
    )


def _perturbed(t: Telemetry, sent: SentPath | None, rng: np.random.Generator) -> Telemetry:
    """Now and then a frame that is not the usual one: previous_path empty (all used), shorter
    (more consumed), the same as sent (none consumed), or not ours (a search, then a reset)."""
    kind = rng.integers(0, 6)
    n_prev = len(t.previous_path_x)
    if kind == 0:
        return t.model_copy(update={"previous_path_x": (), "previous_path_y": ()})
    if kind == 1 and n_prev > 2:
        cut = int(rng.integers(1, n_prev))
        return t.model_copy(
            update={
                "previous_path_x": t.previous_path_x[cut:],
                "previous_path_y": t.previous_path_y[cut:],
            }
        )
    if kind == 2 and sent is not None and len(sent):
        xs, ys = sent.block[:2].tolist()
        return t.model_copy(update={"previous_path_x": tuple(xs), "previous_path_y": tuple(ys)})
    if kind == 3 and n_prev:
        shift = float(rng.choice([0.04, 0.2, 30.0]))
        return t.model_copy(
            update={
                "previous_path_x": tuple(x + shift for x in t.previous_path_x),
                "previous_path_y": t.previous_path_y,
            }
        )
    return t


_SYNCED = (
    "_sent",
    "_remaining",
    "_car",
    "sim_time_s",
    "_driven_since_plan",
    "_straddle_steps",
    "_plan",
    "_lane",
    "_target_lane",
    "_lane_change_active",
)


@pytest.mark.parametrize(
    ("policy", "traffic", "seed", "ticks"),
    [("rule-based", "udacity", 0, 1), ("random", "dense", 4, 3), ("random", "udacity", 9, 2)],
)
def test_sync_is_the_earlier_sync_frame_by_frame(
    policy: str, traffic: str, seed: int, ticks: int
) -> None:
    """Two controllers take the same frames: one syncs as it now does, the other as it did;
    their state after each sync and their answers are the same. Before a third of the frames,
    both also sync with a perturbed copy of it (then put back as they were)."""
    now = make_controller(policy, None, seed)
    then = make_controller(policy, None, seed)
    then._sync = lambda t: _reference_sync(then, t)  # type: ignore[method-assign]
    rng = np.random.default_rng(seed)
    sim = MockSim(None, traffic, seed)
    sim.reset(seed)
    perturbed = 0
    for _ in range(500):
        t = sim_telemetry(sim)
        odd = _perturbed(t, now._sent, rng)
        if odd is not t:
            perturbed += 1
            saved = [
                ({name: getattr(c, name) for name in _SYNCED}, c.stats.resets) for c in (now, then)
            ]
            now._sync(odd)
            then._sync(odd)
            assert _sync_state(now) == _sync_state(then)
            for c, (fields, resets) in zip((now, then), saved, strict=True):
                for name, value in fields.items():
                    setattr(c, name, value)
                c.stats.resets = resets
        now._sync(t)
        then._sync(t)
        assert _sync_state(now) == _sync_state(then)
        # The rest of the frame, as on_telemetry runs it after the sync.
        answers = []
        for c in (now, then):
            c.stats.frames += 1
            scene = c._observe_scene(t)
            action = c.policy.act(scene) if c.decision_due() else None
            answers.append(c.plan(action))
        assert answers[0] == answers[1]
        sim.apply_control(answers[0].next_x, answers[0].next_y)
        sim.advance(ticks)
    assert perturbed > 50


# ---- the road's curvature ahead -------------------------------------------------------------


def _reference_curvature_ahead(tables: MapTables, s_m: float, v_mps: float) -> float:
    """MapTables.curvature_ahead as it was: the max over the window's slice(s)."""
    kappa = tables.abs_curvature_list
    n = len(kappa)
    i = int(math.fmod(s_m, tables.max_s)) % n
    span = int(v_mps) + 2
    if i + span <= n:
        return max(kappa[i : i + span])
    return max(max(kappa[i:]), max(kappa[: i + span - n]))


@settings(max_examples=300, deadline=None)
@given(
    s=st.one_of(
        st.floats(min_value=-3e4, max_value=3e4, allow_nan=False),
        st.sampled_from([0.0, -0.0, 0.5, -0.5, 6944.9, 6945.6, 13891.0]),
    ),
    v=st.one_of(st.floats(min_value=-1.0, max_value=60.0), st.sampled_from([0.0, 1e4, 1e5])),
    real=st.booleans(),
)
def test_curvature_ahead_is_the_max_over_its_window(
    generated_track: Track, s: float, v: float, real: bool
) -> None:
    """The window maxima (built once per span) are the slices' max, wrapping included."""
    tables = map_tables(_track(generated_track, real), PlannerConfig())
    assert tables.curvature_ahead(s, v) == _reference_curvature_ahead(tables, s, v)


def test_curvature_ahead_of_a_table_with_nan_is_still_the_slice_max() -> None:
    kappa = np.array([0.1, math.nan, 0.3, 0.2, 0.0])
    tables = MapTables(5.0, np.ones(5), kappa, np.zeros((2, 5)))
    for s in (0.0, 1.0, 2.5, 4.0):
        for v in (0.0, 1.0, 3.0, 9.0):
            got = tables.curvature_ahead(s, v)
            want = _reference_curvature_ahead(tables, s, v)
            assert np.float64(got).tobytes() == np.float64(want).tobytes()
    with pytest.raises(ValueError):  # an empty window, as before
        tables.curvature_ahead(1.0, -3.5)


def test_braking_floor_is_pythons_max_and_min() -> None:
    """speed.braking_floor (conditionals) against the max/min form, NaN, infinities and signed
    zeros included, interpreted and compiled."""
    edges = [0.0, -0.0, 1.0, -1.0, 3.0, 9.0, math.nan, math.inf, -math.inf, 1e308, 5e-324]
    compiled = numba.njit(cache=False)(lambda a, b, c, d: braking_floor(a, b, c, d))
    for args in itertools.product(edges, repeat=4):
        want = struct.pack("<d", _braking_floor(*args))
        assert struct.pack("<d", braking_floor(*args)) == want, args
        assert struct.pack("<d", compiled(*args)) == want, args
