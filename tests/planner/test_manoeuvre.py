"""The whole-manoeuvre check on hand-made scenes (planner/manoeuvre.py, the controller's use).

Each property is judged by an independent simulation of the other car, not by the check's own
formula: a follower that drives at its worst-case speed until it has seen us for its reaction
time and then brakes must never touch us when the check says safe.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_controller import LaneChangeController
from planner.lateral import LateralPlan
from planner.manoeuvre import (
    FOLLOWER_ACCEL_MPS2,
    FOLLOWER_BRAKE_MPS2,
    FOLLOWER_REACTION_S,
    FOLLOWER_SEES_M,
    TRAFFIC_MAX_SPEED_MPS,
    assess,
    straddle_run,
)
from planner.safety import cars_to_check, predict_ego
from planner.scene import Scene, SceneCar
from planner.speed import speed_profile
from planner.track import Track
from tests.planner.harness import Car, EgoSim, drive

DT = 0.02
TIMES = np.arange(0, 251) * DT
CONTACT_LENGTH_M = 4.47
CONTACT_WIDTH_M = 2.43


def _change(d0: float, d1: float, v: float, length_m: float) -> LateralPlan:
    return LateralPlan.between(100.0, d0, 0.0, 0.0, 100.0 + length_m, d1)


def _scene(cars: list[SceneCar], d: float = 6.0) -> Scene:
    return Scene(100.0, d, 20.0, 1, 1, False, tuple(cars), 7000.0)


def _follower_touches(
    gap: float, v0: float, uncertain: bool, d_car: float, ego_ds: np.ndarray, ego_d: np.ndarray
) -> bool:
    """Simulate the follower step by step: its worst-case speed (60 MPH at full acceleration
    when uncertain) until it has seen us for its reaction time, then braking to our speed."""
    s = gap
    v = v0
    seen = 0
    for k in range(1, len(ego_ds)):
        ego_v = (ego_ds[k] - ego_ds[k - 1]) / DT
        across = abs(d_car - ego_d[k])
        along = s - ego_ds[k]
        if along < 0.0 and across < FOLLOWER_SEES_M:
            seen += 1
        if seen > FOLLOWER_REACTION_S / DT:
            v = max(ego_v, v - FOLLOWER_BRAKE_MPS2 * DT)
        elif uncertain:
            v = min(TRAFFIC_MAX_SPEED_MPS, v + FOLLOWER_ACCEL_MPS2 * DT)
        s += v * DT
        along = s - ego_ds[k]
        if abs(along) < CONTACT_LENGTH_M and across < CONTACT_WIDTH_M:
            return True
    return False


@settings(max_examples=200, deadline=None)
@given(
    gap=st.floats(-90.0, -3.0),
    v_car=st.floats(5.0, 30.0),
    v_ego=st.floats(8.0, 22.0),
    uncertain=st.booleans(),
)
def test_a_car_closing_from_behind_in_the_target_lane(
    gap: float, v_car: float, v_ego: float, uncertain: bool
) -> None:
    # Ego lane 1 -> 0 at constant speed over 2.4 s; the car in lane 0 behind.
    plan = _change(6.0, 2.0, v_ego, v_ego * 2.4)
    ego = predict_ego(plan, 100.0, TIMES, v_ego * TIMES)
    car = SceneCar(3, 0, 100.0 + gap, 2.0, gap, v_car, v_car - v_ego)
    speeds = np.full(TIMES.shape, v_ego)
    verdict = assess([("nominal", ego, speeds)], [car], 6.0, {}, {3} if uncertain else set())
    if verdict.safe:
        assert not _follower_touches(gap, v_car, uncertain, 2.0, ego.ds_m, ego.d_m)
    else:
        assert verdict.car_id == 3 and "car 3 predicted" in verdict.reason()
    # A fast car right behind is always refused.
    if gap > -15.0 and v_car > v_ego + 3.0:
        assert not verdict.safe


@settings(max_examples=100, deadline=None)
@given(gap=st.floats(-8.0, 8.0), rate=st.floats(0.8, 2.0))
def test_a_car_cutting_in_from_the_far_lane_during_the_change(gap: float, rate: float) -> None:
    # Ego lane 0 -> 1 at 20 m/s; a car in lane 2 level with us moving left into lane 1.
    plan = _change(2.0, 6.0, 20.0, 48.0)
    ego = predict_ego(plan, 100.0, TIMES, 20.0 * TIMES)
    car = SceneCar(8, 2, 100.0 + gap, 10.0, gap, 20.0, 0.0)
    scene = _scene([car], d=2.0)
    assert cars_to_check(scene, 1, 3.0, {8: -rate}) == [car]
    speeds = np.full(TIMES.shape, 20.0)
    verdict = assess([("nominal", ego, speeds)], [car], 10.0, {8: -rate})
    assert not verdict.safe and verdict.car_id == 8
    # Keeping its lane, the same car does not stop the change.
    assert cars_to_check(scene, 1, 3.0, {8: 0.0}) == []


class _Script:
    def __init__(self, actions: list[Action]) -> None:
        self.actions = actions

    def act(self, scene: object) -> Action:
        return self.actions.pop(0) if self.actions else Action.KEEP


def test_abort_with_a_car_alongside(
    generated_track: Track, caplog: pytest.LogCaptureFixture
) -> None:
    # Ego lane 1 at 20 m/s starts a change left into an empty lane 0; 0.4 s later a fast car
    # appears in lane 0 just behind. The controller turns back and the car never touches us.
    sim = EgoSim.at(generated_track, 500.0, 6.0)
    controller = LaneChangeController(generated_track, _Script([Action.LEFT]), PlannerConfig())
    drive(controller, sim, 1.2, 3, start_speed_mps=20.0)
    assert controller.stats.lane_changes == 1 and controller.lane_change_active
    s_ego, _ = generated_track.to_frenet(np.array([sim.x]), np.array([sim.y]))
    sim.cars.append(Car(7, float(s_ego[0]) - 12.0, 2.0, 26.0))
    contact = False
    with caplog.at_level(logging.INFO, logger="planner"):
        while sim.ticks < 8.0 / DT:
            control = controller.on_telemetry(sim.telemetry())
            sim.apply(control.next_x, control.next_y)
            sim.advance(3)
            s, d = generated_track.to_frenet(np.array([sim.x]), np.array([sim.y]))
            along = sim.cars[0].s_m - float(s[0])
            contact |= abs(along) < CONTACT_LENGTH_M and abs(2.0 - float(d[0])) < CONTACT_WIDTH_M
    assert controller.stats.aborts >= 1
    assert not contact
    assert controller.lane == 1 and not controller.lane_change_active
    assert any("aborted" in r.message and "car 7 predicted" in r.message for r in caplog.records)


@settings(max_examples=150, deadline=None)
@given(
    v0=st.floats(5.0, 22.0),
    extra_m=st.floats(2.0, 80.0),
    v_leader_share=st.floats(0.0, 0.8),
)
def test_a_stop_with_a_fast_follower_brakes_no_harder_than_needed(
    v0: float, extra_m: float, v_leader_share: float
) -> None:
    # A slower (or stopped) car ahead; a fast car close behind us. With the follower flag the
    # ego never brakes harder than it does without it, and still never reaches the leader.
    cfg = PlannerConfig()
    v_l = v0 * v_leader_share
    gap = cfg.car_length_m + 1.0 + (v0 - v_l) ** 2 / (2.0 * cfg.max_decel_mps2) + extra_m
    leaders = [(gap, v_l)]
    n = 300
    _, a_free, dist_free = speed_profile(v0, 0.0, n, leaders, cfg.cruise_speed_mps, cfg)
    _, a_cap, dist = speed_profile(
        v0, 0.0, n, leaders, cfg.cruise_speed_mps, cfg, close_follower=True
    )
    assert a_cap.min() >= a_free.min() - 1e-9
    # Never into the leader, wherever braking as hard as allowed stays clear of it.
    t = np.arange(1, n + 1) * DT
    room = gap + v_l * t - cfg.car_length_m
    if np.all(dist_free <= room):
        assert np.all(dist <= room + 1e-6)


def test_straddle_rule_counts_spent_steps() -> None:
    d = [6.0] * 3 + [4.0] * 20 + [2.0]
    assert straddle_run(d) == 20
    assert straddle_run([4.0] * 5 + [2.0], spent_steps=140) == 145
    assert straddle_run([2.0] + [4.0] * 5, spent_steps=140) == 5


def test_unchecked_policies_keep_the_straddle_rule(generated_track: Track) -> None:
    # A change into a car alongside, unchecked (the `dqn` row): no collision check, but a
    # change predicted to stop mid-move is refused or turned back, so the car never sits
    # astride the line longer than the monitor allows.
    sim = EgoSim.at(generated_track, 300.0, 10.0, [Car(0, 300.0, 6.0, 6.0)])
    controller = LaneChangeController(
        generated_track, _Script([Action.LEFT] * 20), PlannerConfig(), safety_check=False
    )
    drive(controller, sim, 12.0, 6, start_speed_mps=0.0)
    _, d = generated_track.to_frenet(np.array(sim.visited_x), np.array(sim.visited_y))
    assert straddle_run(d) <= 150
    assert math.isfinite(float(d.max()))


def test_close_follower_softens_needlessly_hard_braking() -> None:
    # 20 m/s, 20 m behind a car at 15 m/s: IDM alone brakes at the 8 m/s² limit; matching the
    # leader's speed needs under 1 m/s², so with a car close behind the comfortable 3 suffice.
    cfg = PlannerConfig()
    _, a_free, _ = speed_profile(20.0, 0.0, 100, [(20.0, 15.0)], cfg.cruise_speed_mps, cfg)
    _, a_cap, dist = speed_profile(
        20.0, 0.0, 100, [(20.0, 15.0)], cfg.cruise_speed_mps, cfg, close_follower=True
    )
    assert a_free.min() < -7.0
    assert a_cap.min() >= -cfg.comfort_decel_mps2 - 1e-9
    t = np.arange(1, 101) * DT
    assert np.all(dist + cfg.car_length_m < 20.0 + 15.0 * t)


def _curvature_leaving_comfort_only(cfg: PlannerConfig, v_mps: float) -> float:
    """A path curvature at which, at v_mps, the budget leaves less than the comfortable
    deceleration for braking (so the cap there is exactly comfort)."""
    a_n = math.sqrt(cfg.accel_budget_mps2**2 - (0.5 * cfg.comfort_decel_mps2) ** 2)
    return (a_n - cfg.accel_noise_mps2) / (v_mps * v_mps)


def test_urgent_braking_under_a_curvature_cap_ramps_in_at_once() -> None:
    # Mid-change (the plan's curvature in the budget) a car stands 30 m ahead: the wanted
    # braking is far beyond comfort, the budget caps it at comfort. The cap must be reached at
    # the emergency rate, not ramped in at the normal 3 m/s^3 (1 s to reach 3 m/s^2: random
    # lap 4000010 hit a braking car that way).
    cfg = PlannerConfig()
    kappa = _curvature_leaving_comfort_only(cfg, 20.0)
    _, acc, _ = speed_profile(20.0, 0.0, 50, [(30.0, 0.0)], cfg.cruise_speed_mps, cfg, kappa)
    steps_to_cap = cfg.comfort_decel_mps2 / (cfg.emergency_jerk_mps3 * DT)
    assert acc[math.ceil(steps_to_cap)] <= -cfg.comfort_decel_mps2 + 1e-9


@settings(max_examples=60, deadline=None)
@given(v0=st.floats(12.0, 22.0), extra_m=st.floats(0.0, 5.0))
def test_braking_frees_room_for_more_braking_beside_a_curved_path(
    v0: float, extra_m: float
) -> None:
    # The lateral acceleration of a curved path falls with v^2: as the car slows, the budget
    # allows harder braking (the cap is judged at each step's speed, never above max_decel),
    # and the total stays within the budget at every step. A car stands where stopping needs
    # about 6 m/s^2, twice the comfort that the budget leaves at the start.
    cfg = PlannerConfig()
    gap_m = cfg.car_length_m + cfg.min_gap_m + v0 * v0 / 12.0 + extra_m
    kappa = _curvature_leaving_comfort_only(cfg, v0)
    v, acc, _ = speed_profile(v0, 0.0, 150, [(gap_m, 0.0)], cfg.cruise_speed_mps, cfg, kappa)
    assert acc.min() < -cfg.comfort_decel_mps2 - 0.5
    assert acc.min() >= -cfg.max_decel_mps2 - 1e-9
    speeds = np.concatenate([[v0], v[:-1]])  # the speed each step's cap was judged at
    a_n = speeds * speeds * kappa + cfg.accel_noise_mps2
    hard = acc < -cfg.comfort_decel_mps2 - 1e-9
    assert np.all(np.hypot(acc[hard], a_n[hard]) <= cfg.accel_budget_mps2 + 1e-6)
