"""The safety assessment's compiled kernels and restructured wrappers give the earlier bits.

Two kinds of proof, both exact (bytes, not approximate; the lap fingerprint,
scripts/lap_fingerprint.py, relies on them):
- every `@numba.njit` kernel against its own source run by the interpreter (`kernel.py_func`),
  over arbitrary inputs, NaN and infinities included where the caller could pass them;
- every restructured wrapper against the earlier implementation, kept below as a reference
  (the matrix margins of planner/manoeuvre.py, the list forms of
  cars_to_check and potential_cut_ins, stop_risk's earlier order, numpy's linspace).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Collection, Mapping, Sequence
from dataclasses import astuple, dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import PlannerConfig
from planner.cut_ins import (
    EGO_CLEAR_GAP_M,
    EGO_SEEN_M,
    LANE_BAND_M,
    LANE_CLEAR_GAP_M,
    MIN_CHANGE_SPEED_MPS,
    SETTLED_M,
    TRAFFIC_LATERAL_MPS,
    potential_cut_ins,
)
from planner.ego_prediction import (
    LEADER_BRAKE_FACTOR,
    PREDICTION_STEP_S,
    predict_scenarios,
    stop_risk,
)
from planner.lane_change_plan import PROBE_POINTS, probe_grid
from planner.lateral import LateralPlan
from planner.manoeuvre import (
    DT_S,
    FOLLOWER_ACCEL_MPS2,
    FOLLOWER_BRAKE_MPS2,
    FOLLOWER_REACTION_S,
    FOLLOWER_SEES_M,
    LATERAL_CONFLICT_M,
    STOPPED_MPS,
    TRAFFIC_MAX_SPEED_MPS,
    Assessment,
    _car_table,
    _stop_index_kernel,
    _straddle_kernel,
    _worst_kernel,
    assess,
    straddle_run,
)
from planner.map_tables import MapTables, _monitor_d_kernel, map_tables
from planner.safety import (
    CHANGING_LANES_MPS,
    EgoPrediction,
    along_plan,
    cars_to_check,
    ego_d_at,
    lateral_destination_m,
    plan_d_at,
    plan_params,
    predict_ego,
)
from planner.scene import LANE_COUNT, Scene, SceneCar, lane_centre_m, lane_of
from planner.sent_path import PointState
from planner.speed import speed_profile
from planner.track import Track

FloatArray = np.ndarray
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)


def _bits(value: object) -> object:
    """A value whose equality is bit equality (NaN equals itself, -0.0 differs from 0.0)."""
    if isinstance(value, float | np.floating):
        return struct.pack("<d", float(value))
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, tuple | list):
        return tuple(_bits(v) for v in value)
    return value


def _same(a: object, b: object) -> bool:
    return _bits(a) == _bits(b)


def _array(draw: st.DrawFn, n: int, elements: st.SearchStrategy[float]) -> FloatArray:
    return np.array(draw(st.lists(elements, min_size=n, max_size=n)), dtype=np.float64)


# ---- the earlier implementations (references) --------------------------------------------


@dataclass(frozen=True, slots=True)
class _Cars:
    """The earlier car columns of planner/manoeuvre.py."""

    ids: list[int]
    gap_m: FloatArray
    speed_mps: FloatArray
    d_m: FloatArray
    rate_mps: FloatArray
    d_lo_m: FloatArray
    d_hi_m: FloatArray
    uncertain_behind: list[bool]
    contact_only: list[bool]

    @classmethod
    def of(
        cls,
        cars: Sequence[SceneCar],
        lateral_speeds: Mapping[int, float],
        uncertain_ids: Collection[int],
        contact_only_ids: Collection[int],
    ) -> _Cars:
        rates = [lateral_speeds.get(c.id, 0.0) for c in cars]
        dests = [lateral_destination_m(c.d_m, r) for c, r in zip(cars, rates, strict=True)]
        d_now = [c.d_m for c in cars]

        def col(values: list[float]) -> FloatArray:
            return np.array(values, dtype=np.float64)[:, None]

        return cls(
            ids=[c.id for c in cars],
            gap_m=col([c.gap_m for c in cars]),
            speed_mps=col([c.speed_mps for c in cars]),
            d_m=col(d_now),
            rate_mps=col(rates),
            d_lo_m=col([min(d, e) for d, e in zip(d_now, dests, strict=True)]),
            d_hi_m=col([max(d, e) for d, e in zip(d_now, dests, strict=True)]),
            uncertain_behind=[c.id in uncertain_ids and c.gap_m < 0.0 for c in cars],
            contact_only=[c.id in contact_only_ids for c in cars],
        )


def _reference_margins(
    ego: EgoPrediction,
    ego_v: FloatArray,
    cars: _Cars,
    uncertain: bool,
    threshold_m: float,
    followers_only: bool,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The earlier matrix form (cars x times) of the margins."""
    t = ego.times_s
    v0 = cars.speed_mps
    pos = v0 * t
    v_car = np.repeat(v0, len(t), axis=1)
    if uncertain:
        rows = [
            j
            for j, flag in enumerate(cars.uncertain_behind)
            if flag and float(v0[j, 0]) < TRAFFIC_MAX_SPEED_MPS
        ]
        if rows:
            v = v0[rows]
            t_up = (TRAFFIC_MAX_SPEED_MPS - v) / FOLLOWER_ACCEL_MPS2
            early = v * t + 0.5 * FOLLOWER_ACCEL_MPS2 * t * t
            at_up = v * t_up + 0.5 * FOLLOWER_ACCEL_MPS2 * t_up * t_up
            late = at_up + TRAFFIC_MAX_SPEED_MPS * (t - t_up)
            pos[rows] = np.where(t < t_up, early, late)
            v_car[rows] = np.minimum(TRAFFIC_MAX_SPEED_MPS, v + FOLLOWER_ACCEL_MPS2 * t)
    along = cars.gap_m + pos - ego.ds_m
    car_d = np.clip(cars.d_m + cars.rate_mps * t, cars.d_lo_m, cars.d_hi_m)
    across = np.abs(car_d - ego.d_m)
    dist = np.hypot(along, across)
    behind = along < 0.0
    conflict = behind & (across < LATERAL_CONFLICT_M)
    closing = np.maximum(v_car - ego_v, 0.0)
    extra = closing * closing / (2.0 * FOLLOWER_BRAKE_MPS2)
    required = threshold_m + np.where(conflict, extra, 0.0)
    margin = dist - required
    sees = behind & (across < FOLLOWER_SEES_M)
    react = round(FOLLOWER_REACTION_S / max(float(t[1] - t[0]), 1e-3)) if len(t) > 1 else 0
    window = react + 1
    seen = np.cumsum(sees, axis=1, dtype=np.int64)
    seen[:, window:] -= seen[:, :-window].copy()
    full = seen >= window
    after = np.logical_or.accumulate(full, axis=1)
    margin = np.where(after & behind, np.inf, margin)
    if followers_only:
        margin = np.where(behind, margin, np.inf)
    contact = [j for j, flag in enumerate(cars.contact_only) if flag]
    if contact:
        margin[contact] = np.where(across[contact] < LATERAL_CONFLICT_M, margin[contact], np.inf)
    return margin, dist, required


def _reference_straddle_run(d_m: FloatArray, spent_steps: int, steps_per_sample: int) -> int:
    run = spent_steps
    longest = 0
    for d in np.asarray(d_m, dtype=np.float64).tolist():
        if (3.05 < d < 4.95) or (7.05 < d < 8.95):
            run += steps_per_sample
            if run > longest:
                longest = run
        else:
            run = 0
    return longest


def _reference_assess(
    scenarios: Sequence[tuple[str, EgoPrediction, FloatArray]],
    cars: Sequence[SceneCar],
    threshold_m: float,
    lateral_speeds: Mapping[int, float] | None = None,
    uncertain_ids: Collection[int] = (),
    spent_straddle_steps: int = 0,
    contact_only_ids: Collection[int] = (),
    destination_m: float | None = None,
    straddle_d_m: FloatArray | None = None,
) -> Assessment:
    """planner/manoeuvre.py `assess` before its margins were compiled."""
    vd = lateral_speeds or {}
    best: tuple[float, int | None, float | None, float, float, str] = (
        math.inf,
        None,
        None,
        math.inf,
        threshold_m,
        scenarios[0][0],
    )
    table = _Cars.of(cars, vd, uncertain_ids, contact_only_ids) if cars else None
    first_conflict = math.inf
    for index, (name, ego, ego_v) in enumerate(scenarios):
        if table is None:
            break
        margin, dist, required = _reference_margins(
            ego, ego_v, table, index == 0, threshold_m, followers_only=index > 0
        )
        bites = np.flatnonzero((margin < 0.0).any(axis=0))
        if len(bites):
            first_conflict = min(first_conflict, float(ego.times_s[int(bites[0])]))
        worst = np.argmin(margin, axis=1).tolist()
        for j, k in enumerate(worst):
            if margin[j, k] < best[0]:
                best = (
                    float(margin[j, k]),
                    table.ids[j],
                    float(ego.times_s[k]),
                    float(dist[j, k]),
                    float(required[j, k]),
                    name,
                )
    _, nominal, nominal_v = scenarios[0]
    sample = max(1, round(float(nominal.times_s[1] - nominal.times_s[0]) / DT_S))
    monitor_d = nominal.d_m if straddle_d_m is None else straddle_d_m
    straddle = _reference_straddle_run(monitor_d, spent_straddle_steps, sample)
    stops_at = None
    if destination_m is not None:
        stuck = (nominal_v < STOPPED_MPS) & (np.abs(nominal.d_m - destination_m) > 0.3)
        if stuck.any():
            stops_at = float(nominal.d_m[int(np.argmax(stuck))])
    return Assessment(
        best[0], best[1], best[2], best[3], best[4], best[5], straddle, stops_at, first_conflict
    )


def _reference_monitor_d_many(tables: MapTables, s_m: FloatArray, d_m: FloatArray) -> FloatArray:
    table = tables.monitor_offset_m
    i = np.fmod(s_m, tables.max_s).astype(np.int64) % table.shape[1]
    result: FloatArray = d_m + np.where(d_m < 6.0, table[0, i], table[1, i])
    return result


def _reference_cars_to_check(
    scene: Scene, target_lane: int, corridor_m: float, lateral_speeds: Mapping[int, float]
) -> list[SceneCar]:
    centre = lane_centre_m(target_lane)
    vd = lateral_speeds
    return [
        c
        for c in scene.cars
        if c.lane == target_lane
        or abs(c.d_m - centre) < corridor_m
        or abs(lateral_destination_m(c.d_m, vd.get(c.id, 0.0)) - centre) < corridor_m
    ]


def _reference_potential_cut_ins(
    scene: Scene, target: int, ego_d_m: float, lateral_speeds: Mapping[int, float]
) -> dict[int, float]:
    centre = lane_centre_m(target)
    ego_lane = lane_of(ego_d_m)
    sides = [lane for lane in (target - 1, target + 1) if 0 <= lane < LANE_COUNT]
    ego_seen = abs(ego_d_m - centre) <= EGO_SEEN_M
    in_target = [c for c in scene.cars if abs(c.d_m - centre) <= LANE_BAND_M]
    out: dict[int, float] = {}
    for car in scene.cars:
        lane = lane_of(car.d_m)
        if lane == ego_lane or lane not in sides:
            continue
        if abs(car.d_m - lane_centre_m(lane)) > SETTLED_M:
            continue
        rate = lateral_speeds.get(car.id, 0.0)
        if abs(rate) >= CHANGING_LANES_MPS and lateral_destination_m(car.d_m, rate) == centre:
            continue
        if car.speed_mps <= MIN_CHANGE_SPEED_MPS:
            continue
        if ego_seen and abs(car.gap_m) <= EGO_CLEAR_GAP_M:
            continue
        if any(
            other.id != car.id and abs(other.gap_m - car.gap_m) <= LANE_CLEAR_GAP_M
            for other in in_target
        ):
            continue
        out[car.id] = TRAFFIC_LATERAL_MPS if centre > car.d_m else -TRAFFIC_LATERAL_MPS
    return out


def _reference_predict_scenarios(
    plan: LateralPlan,
    car: PointState,
    leaders: Sequence[tuple[float, float]],
    kappa: float,
    v_cap: float,
    close_follower: bool,
    config: PlannerConfig,
) -> list[tuple[str, EgoPrediction, FloatArray]]:
    n = max(1, round(config.safety_horizon_s / PREDICTION_STEP_S))
    times = np.arange(n + 1, dtype=np.float64) * PREDICTION_STEP_S
    out = []
    braking = [(gap, v * LEADER_BRAKE_FACTOR) for gap, v in leaders]
    for name, ahead in (("nominal", leaders), ("leaders brake", braking)):
        v, _, dist = speed_profile(
            car.v, car.a, n, ahead, v_cap, config, kappa, close_follower, step_s=PREDICTION_STEP_S
        )
        ds = np.concatenate([[0.0], dist])
        speeds = np.concatenate([[car.v], v])
        out.append((name, predict_ego(plan, car.s, times, ds), speeds))
        if not leaders:
            break
    return out


# ---- kernels against their own source -----------------------------------------------------


@st.composite
def _worst_inputs(draw: st.DrawFn, wild: bool) -> tuple[object, ...]:
    m = draw(st.integers(0, 12))
    n = draw(st.integers(0, 5))
    value = any_float if wild else finite
    times = _array(draw, m, value)
    ego = [_array(draw, m, value) for _ in range(3)]
    cars = _array(draw, 6 * n, value).reshape(n, 6)
    flags = np.array(draw(st.lists(st.booleans(), min_size=2 * n, max_size=2 * n)), dtype=bool)
    return (
        times,
        *ego,
        cars,
        flags.reshape(n, 2),
        draw(st.booleans()),
        draw(value),
        draw(st.booleans()),
        draw(st.integers(1, 6)),
        draw(st.one_of(st.just(math.inf), value)),
    )


@settings(max_examples=300, deadline=None)
@given(args=st.one_of(_worst_inputs(wild=False), _worst_inputs(wild=True)))
def test_worst_kernel_matches_its_source(args: tuple[object, ...]) -> None:
    with np.errstate(all="ignore"):
        assert _same(_worst_kernel(*args), _worst_kernel.py_func(*args))


def test_worst_kernel_refuses_ego_arrays_of_other_lengths() -> None:
    t = np.arange(5.0)
    with pytest.raises(ValueError):
        _worst_kernel(
            t, t[:4], t, t, np.zeros((1, 6)), np.zeros((1, 2), bool), True, 1.0, False, 1, 0.0
        )


@settings(max_examples=200, deadline=None)
@given(
    d=st.lists(st.one_of(st.floats(2.0, 10.0), any_float), max_size=40),
    spent=st.integers(0, 200),
    sample=st.integers(1, 10),
)
def test_straddle_kernel_matches_its_source_and_the_list_loop(
    d: list[float], spent: int, sample: int
) -> None:
    arr = np.array(d, dtype=np.float64)
    got = _straddle_kernel(arr, spent, sample)
    assert got == _straddle_kernel.py_func(arr, spent, sample)
    assert got == straddle_run(d, spent, sample) == _reference_straddle_run(arr, spent, sample)


@settings(max_examples=200, deadline=None)
@given(
    pairs=st.lists(st.tuples(st.one_of(st.floats(0.0, 2.0), any_float), any_float), max_size=20),
    destination=st.one_of(st.floats(0.0, 12.0), any_float),
)
def test_stop_index_kernel_matches_its_source_and_numpy(
    pairs: list[tuple[float, float]], destination: float
) -> None:
    v = np.array([p[0] for p in pairs], dtype=np.float64)
    d = np.array([p[1] for p in pairs], dtype=np.float64)
    got = _stop_index_kernel(v, d, destination)
    assert got == _stop_index_kernel.py_func(v, d, destination)
    with np.errstate(invalid="ignore"):
        stuck = (v < STOPPED_MPS) & (np.abs(d - destination) > 0.3)
    assert got == (int(np.argmax(stuck)) if stuck.any() else -1)


def _plans() -> st.SearchStrategy[LateralPlan]:
    between = st.builds(
        lambda s0, d0, slope, curv, length, d1: LateralPlan.between(
            s0, d0, slope, curv, s0 + length, d1
        ),
        st.floats(-100.0, 7000.0),
        st.floats(-1.0, 13.0),
        st.floats(-0.2, 0.2),
        st.floats(-0.01, 0.01),
        st.floats(0.5, 200.0),
        st.sampled_from([2.0, 6.0, 10.0]),
    )
    hold = st.builds(LateralPlan.hold, st.floats(0.0, 12.0), st.floats(0.0, 7000.0))
    return st.one_of(between, hold)


@settings(max_examples=300, deadline=None)
@given(plan=_plans(), s_now=st.floats(-200.0, 7200.0), ds=st.lists(finite, max_size=30))
def test_the_compiled_plan_gives_the_plans_own_d(
    plan: LateralPlan, s_now: float, ds: list[float]
) -> None:
    """along_plan (compiled), its source and its helpers run by the interpreter, and
    predict_ego's numpy form (LateralPlan.d): one d, bit for bit, holds and finished plans,
    and points before the plan's start included."""
    params = plan_params(plan)
    ds_arr = np.array(ds, dtype=np.float64)
    want = predict_ego(plan, s_now, ds_arr, ds_arr).d_m
    assert _same(np.array([ego_d_at(s_now, x, params) for x in ds], dtype=np.float64), want)
    for x in ds:
        s = max(s_now + x, plan.s0_m)
        assert _same(plan_d_at(params, s), float(plan.d(np.array([s]))[0]))
    zeros = np.zeros(len(ds))
    compiled = along_plan(0.0, s_now, zeros, ds_arr, params)
    assert _same(compiled, along_plan.py_func(0.0, s_now, zeros, ds_arr, params))
    assert _same(compiled[2][1:], want)


@settings(max_examples=200, deadline=None)
@given(
    plan=_plans(),
    s_now=st.floats(-200.0, 7200.0),
    v0=st.floats(0.0, 30.0),
    profile=st.lists(st.tuples(st.floats(0.0, 30.0), st.floats(0.0, 200.0)), max_size=30),
)
def test_along_plan_is_the_concatenation_and_predict_ego(
    plan: LateralPlan, s_now: float, v0: float, profile: list[tuple[float, float]]
) -> None:
    v = np.array([p[0] for p in profile], dtype=np.float64)
    dist = np.array([p[1] for p in profile], dtype=np.float64)
    ds, speeds, d = along_plan(v0, s_now, v, dist, plan_params(plan))
    want_ds = np.concatenate([[0.0], dist])
    assert _same(ds, want_ds)
    assert _same(speeds, np.concatenate([[v0], v]))
    assert _same(d, predict_ego(plan, s_now, want_ds, want_ds).d_m)


@pytest.fixture(scope="module")
def tables(generated_track: Track) -> MapTables:
    return map_tables(generated_track, PlannerConfig())


@settings(max_examples=100, deadline=None)
@given(
    pairs=st.lists(
        st.tuples(
            st.one_of(st.floats(-3.0 * 7000.0, 3.0 * 7000.0), st.integers(-7000, 7000).map(float)),
            st.one_of(st.floats(-2.0, 14.0), st.sampled_from([4.0, 6.0, 8.0])),
        ),
        max_size=60,
    )
)
def test_monitor_d_kernel_matches_its_source_and_numpy(
    tables: MapTables, pairs: list[tuple[float, float]]
) -> None:
    s = np.array([p[0] for p in pairs], dtype=np.float64)
    d = np.array([p[1] for p in pairs], dtype=np.float64)
    got = tables.monitor_d_many(s, d)
    args = (tables.monitor_offset_m, tables.max_s, s, d)
    assert _same(got, _monitor_d_kernel.py_func(*args))
    assert _same(got, _reference_monitor_d_many(tables, s, d))
    assert [tables.monitor_d(a, b) for a, b in pairs] == got.tolist()


@given(stop=st.one_of(st.floats(0.0, 500.0), any_float))
def test_probe_grid_is_numpys_linspace(stop: float) -> None:
    with np.errstate(all="ignore"):
        assert _same(probe_grid(stop), np.linspace(0.0, stop, PROBE_POINTS))


# ---- the wrappers against the earlier implementations --------------------------------------


@st.composite
def _scenes(draw: st.DrawFn) -> tuple[Scene, dict[int, float], set[int], set[int]]:
    n = draw(st.integers(0, 14))
    cars = []
    for i in range(n):
        d = draw(st.one_of(st.floats(-1.0, 13.0), st.sampled_from([2.0, 6.0, 10.0, 4.0, 8.0])))
        gap = draw(st.floats(-120.0, 120.0))
        speed = draw(st.floats(0.0, 30.0))
        cars.append(SceneCar(i, lane_of(d), 100.0 + gap, d, gap, speed, speed - 20.0))
    rates = {
        c.id: draw(st.one_of(st.floats(-2.5, 2.5), st.sampled_from([0.4, -0.4, 0.0])))
        for c in cars
        if draw(st.booleans())
    }
    uncertain = {c.id for c in cars if draw(st.booleans())}
    braking = {c.id for c in cars if draw(st.integers(0, 4)) == 0}
    ego_d = draw(st.sampled_from([2.0, 6.0, 10.0, 4.3, 7.6]))
    scene = Scene(100.0, ego_d, 20.0, lane_of(ego_d), lane_of(ego_d), False, tuple(cars), 7000.0)
    return scene, rates, uncertain, braking


@settings(max_examples=150, deadline=None)
@given(
    case=_scenes(),
    target=st.integers(0, 2),
    leaving=st.one_of(st.none(), st.integers(0, 2)),
    v0=st.floats(0.0, 25.0),
    threshold=st.sampled_from([6.0, 10.0]),
    spent=st.integers(0, 140),
    leaders=st.lists(st.tuples(st.floats(5.0, 120.0), st.floats(0.0, 25.0)), max_size=3),
    close=st.booleans(),
    length=st.floats(20.0, 120.0),
)
def test_the_assessment_of_a_move_keeps_its_earlier_bits(
    tables: MapTables,
    case: tuple[Scene, dict[int, float], set[int], set[int]],
    target: int,
    leaving: int | None,
    v0: float,
    threshold: float,
    spent: int,
    leaders: list[tuple[float, float]],
    close: bool,
    length: float,
) -> None:
    """The controller's path through the check (planner/lane_controller.py `_assess`):
    cut-ins, the cars checked, the predictions, the margins, the straddle and stop rules, the
    room to stop; each step against its earlier form."""
    scene, rates, uncertain, braking = case
    config = PlannerConfig()
    car = PointState(0.0, 0.0, 100.0, scene.ego_d_m, v0, 0.0)
    plan = LateralPlan.between(100.0, scene.ego_d_m, 0.0, 0.0, 100.0 + length, 4.0 * target + 2)
    starts = potential_cut_ins(scene, target, car.d, rates)
    assert list(starts.items()) == list(
        _reference_potential_cut_ins(scene, target, car.d, rates).items()
    )
    speeds = {**rates, **starts}
    cars = cars_to_check(scene, target, config.follow_corridor_m, speeds)
    assert cars == _reference_cars_to_check(scene, target, config.follow_corridor_m, speeds)
    side: set[int] = set()
    if leaving is not None and leaving != target:
        ids = {c.id for c in cars}
        cars += [
            c
            for c in cars_to_check(scene, leaving, config.follow_corridor_m, speeds)
            if c.id not in ids
        ]
        side = {c.id for c in cars} - ids
    kappa = 0.002
    scenarios = predict_scenarios(plan, car, leaders, kappa, 22.0, close, config)
    reference = _reference_predict_scenarios(plan, car, leaders, kappa, 22.0, close, config)
    assert len(scenarios) == len(reference)
    for (name, ego, v), (ref_name, ref_ego, ref_v) in zip(scenarios, reference, strict=True):
        assert name == ref_name and _same(astuple(ego), astuple(ref_ego)) and _same(v, ref_v)
    nominal = scenarios[0][1]
    monitor_d = tables.monitor_d_many(car.s + nominal.ds_m, nominal.d_m)
    args = (scenarios, cars, threshold, speeds, uncertain, spent, side, plan.d_end_m, monitor_d)
    assert _same(astuple(assess(*args)), astuple(_reference_assess(*args)))
    lanes = [target] if leaving is None or leaving == target else [target, leaving]
    risk_args = (plan, lanes, scene, car, leaders, kappa, 22.0, close, braking, rates, config)
    risk = stop_risk(*risk_args)
    assert risk == _reference_stop_risk(*risk_args)
    if not starts:
        assert risk == stop_risk(*risk_args, cars)


@settings(max_examples=150, deadline=None)
@given(case=_scenes(), wild=st.booleans())
def test_car_table_is_the_earlier_columns(
    case: tuple[Scene, dict[int, float], set[int], set[int]], wild: bool
) -> None:
    scene, rates, uncertain, side = case
    if not scene.cars:
        return
    if wild:  # NaN and infinite lateral speeds take lateral_destination_m's own path
        rates = {k: (math.nan if v > 0.0 else -math.inf) for k, v in rates.items()}
    table, flags = _car_table(scene.cars, rates, uncertain, side)
    ref = _Cars.of(scene.cars, rates, uncertain, side)
    columns = (ref.gap_m, ref.speed_mps, ref.d_m, ref.rate_mps, ref.d_lo_m, ref.d_hi_m)
    assert _same(table, np.hstack(columns))
    assert flags[:, 0].tolist() == ref.uncertain_behind
    assert flags[:, 1].tolist() == ref.contact_only


def _reference_stop_risk(
    plan: LateralPlan,
    lanes: Sequence[int],
    scene: Scene,
    car: PointState,
    leaders: Sequence[tuple[float, float]],
    kappa: float,
    v_cap: float,
    close_follower: bool,
    braking_ids: Collection[int],
    lateral_speeds: Mapping[int, float],
    config: PlannerConfig,
) -> object:
    """planner/ego_prediction.py `stop_risk` in its earlier order (the ego's braking profile
    before the cars ahead were asked whether they may brake fully)."""
    from planner.ego_prediction import StopRisk
    from planner.stop_room import (
        STOP_MARGIN_M,
        STOP_REACTION_S,
        brake_trigger,
        braked_speed_mps,
        equivalent_leader,
        stop_margin_m,
    )

    cfg = config
    v_start = max(car.v, cfg.lane_change_min_speed_mps)
    horizon_s = max(0.0, plan.s1_m - car.s) / v_start + cfg.lane_change_slack_s
    ahead: dict[int, SceneCar] = {}
    for lane in lanes:
        for c in _reference_cars_to_check(scene, lane, cfg.follow_corridor_m, lateral_speeds):
            if c.gap_m > 0.0:
                ahead[c.id] = c
    if not ahead:
        return None
    n = max(1, round(cfg.safety_horizon_s / PREDICTION_STEP_S))
    react = min(n, max(1, round(STOP_REACTION_S / PREDICTION_STEP_S)))
    times = np.arange(n + 1, dtype=np.float64) * PREDICTION_STEP_S
    v1, a1, d1 = speed_profile(
        car.v, car.a, react, leaders, v_cap, cfg, kappa, close_follower, step_s=PREDICTION_STEP_S
    )
    moved = float(d1[-1])
    t_react = react * PREDICTION_STEP_S
    later = [(gap + v_l * t_react - moved, v_l) for gap, v_l in leaders]
    worst = None
    for c in ahead.values():
        trigger = brake_trigger(c, scene.cars, lateral_speeds, horizon_s)
        if trigger is None:
            continue
        floor = braked_speed_mps(trigger, trigger.id in braking_ids)
        gap_eq, v_eq = equivalent_leader(c.gap_m + c.speed_mps * t_react, c.speed_mps, floor)
        _, _, d2 = speed_profile(
            float(v1[-1]),
            float(a1[-1]),
            n - react,
            [*later, (gap_eq - moved, v_eq)],
            v_cap,
            cfg,
            kappa,
            close_follower,
            step_s=PREDICTION_STEP_S,
        )
        ds = np.concatenate(([0.0], d1, moved + d2))
        ego_d = plan.d(np.maximum(car.s + ds, plan.s0_m))
        rate = lateral_speeds.get(c.id, 0.0)
        dest = lateral_destination_m(c.d_m, rate)
        car_d = np.clip(c.d_m + rate * times, min(c.d_m, dest), max(c.d_m, dest))
        side_by_side = np.abs(car_d - ego_d) < LATERAL_CONFLICT_M
        margin, at, first = stop_margin_m(
            c.gap_m, c.speed_mps, floor, times, ds, cfg.car_length_m, side_by_side
        )
        if margin < 0.0 and (worst is None or margin < worst.margin_m):
            required = cfg.car_length_m + STOP_MARGIN_M
            worst = StopRisk(c.id, trigger.id, margin, at, margin + required, required, first)
    return worst
