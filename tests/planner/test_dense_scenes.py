"""Regressions for the dense-traffic collisions of the soundness sweep (issue 10), as hand-made
scenes: the ego keeps its lane (keep-lane policy) and one scripted car does what the mock's
dense traffic did.

Root cause: a car merging from the next lane was followed only once its d was within 3 m of
ours, by then a few metres ahead and far slower (sweep lap rule-based #2, seed 3000002,
t = 341-343 s: car 22 merged 14 m ahead braking from 20 to 6 MPH, the ego at 29-34 MPH). The
same in every other reproduced dense collision: the car that was hit, or the one whose stop
made the ego's leader stop dead, had merged into its lane just ahead. The dense profile allows
such merges from 10 m (PROTOCOL.md §8: 20 m) whenever the ego, braking fully at once, could stop.
The full-brake scenes are guards (they also pass without the fix): a leader that brakes fully
from steady following is stopped for.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_controller import LaneChangeController
from planner.lateral import LateralPlan
from planner.limits import DT_S
from planner.manoeuvre import Assessment
from planner.policies import KeepLanePolicy
from planner.track import Track
from tests.planner.harness import AskOnce, Car, EgoSim

CAR_LENGTH_M = 4.47
CAR_WIDTH_M = 2.43

Script = Callable[[Car, float, float], None]  # (car, t in s, ego s in m)


def _run(
    track: Track, ego_s_m: float, ego_d_m: float, ego_mps: float, car: Car, script: Script
) -> tuple[float, float]:
    """Closed loop, one tick per frame, for 8 s: the smallest bumper gap (m) to the car while
    the two overlap laterally (negative: the boxes overlapped), and the ego's lowest speed.
    (A straight-box approximation: both cars are taken to point along the road.)"""
    sim = EgoSim.at(track, ego_s_m, ego_d_m, [car])
    controller = LaneChangeController(track, KeepLanePolicy(), PlannerConfig())
    first = True
    worst = np.inf
    slowest = np.inf
    while sim.ticks < 8.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(ego_mps if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        sim.advance(1)
        s, d = track.to_frenet(sim.x, sim.y)
        script(car, sim.ticks * DT_S, float(s[0]))
        if abs(car.d_m - float(d[0])) < CAR_WIDTH_M:
            worst = min(worst, abs(car.s_m - float(s[0])) - CAR_LENGTH_M)
        slowest = min(slowest, sim.speed_mps)
    return float(worst), float(slowest)


def _cut_in(within_m: float, to_d_m: float, slow_to_mps: float, decel_mps2: float) -> Script:
    """Once within_m ahead of the ego (centre to centre): sideways at 1.6 m/s (the mock's rate)
    to to_d_m, braking at decel_mps2 to slow_to_mps (a car leaving a stopped queue)."""
    started = [False]

    def script(car: Car, t: float, ego_s_m: float) -> None:
        started[0] = started[0] or car.s_m - ego_s_m <= within_m
        if not started[0]:
            return
        step = 1.6 * DT_S
        car.d_m = max(to_d_m, car.d_m - step) if car.d_m > to_d_m else min(to_d_m, car.d_m + step)
        car.speed_mps = max(slow_to_mps, car.speed_mps - decel_mps2 * DT_S)

    return script


def _full_brake(start_s: float) -> Script:
    def script(car: Car, t: float, ego_s_m: float) -> None:
        if t >= start_s:
            car.speed_mps = max(0.0, car.speed_mps - 10.0 * DT_S)

    return script


@pytest.mark.parametrize(("from_d", "ego_d"), [(6.0, 2.0), (2.0, 6.0), (10.0, 6.0)])
def test_a_car_merging_ahead_is_followed_from_its_first_sideways_move(
    generated_track: Track, from_d: float, ego_d: float
) -> None:
    # Lap rule-based #2's scene: the ego at about 13 m/s (29 MPH), a car in the next lane at
    # 9 m/s (20 MPH) that, 18.8 m ahead, merges into our lane braking at 6 m/s^2 to 2.5 m/s.
    car = Car(7, 324.0, from_d, 9.0)
    gap, _ = _run(generated_track, 300.0, ego_d, 13.0, car, _cut_in(18.8, ego_d, 2.5, 6.0))
    assert gap > 0.5


def test_a_car_leaving_for_the_far_lane_is_no_cut_in(generated_track: Track) -> None:
    # Ego in lane 0; the car 25 m ahead in lane 1, slower, moves over to lane 2 (away from us):
    # no reason to brake.
    car = Car(7, 325.0, 6.0, 12.0)
    gap, slowest = _run(generated_track, 300.0, 2.0, 15.0, car, _cut_in(20.0, 10.0, 12.0, 0.0))
    assert gap == np.inf
    assert slowest > 14.0


@pytest.mark.parametrize("ego_mps", [15.6, 21.0])
def test_the_ego_stops_behind_a_leader_that_brakes_fully(
    generated_track: Track, ego_mps: float
) -> None:
    # Following in our lane at the same speed, 20 m ahead; after 4 s it brakes at 10 m/s^2 to 0.
    car = Car(5, 320.0, 6.0, ego_mps)
    gap, _ = _run(generated_track, 300.0, 6.0, ego_mps, car, _full_brake(4.0))
    assert gap > 0.5


def test_a_leader_braking_hard_is_answered_at_once_even_with_a_follower_close_behind(
    generated_track: Track,
) -> None:
    # Dense, real map, seed 1777003 (3 ticks a frame): following a car at 20.7 m/s, 16 m
    # apart, with a car 10 m behind us; the leader braked at 11 m/s^2 to 2.7 m/s. The limit on
    # our braking in front of a close follower (it assumes the leader holds its speed) kept us
    # at about 3 m/s^2 for 0.7 s, and we hit the leader. A leader seen braking hard lifts it.
    leader = Car(5, 321.3, 6.0, 20.7)
    follower = Car(6, 290.0, 6.0, 20.7)  # stays 10 m behind: it brakes with us (traffic rule)
    sim = EgoSim.at(generated_track, 300.0, 6.0, [leader, follower])
    controller = LaneChangeController(generated_track, KeepLanePolicy(), PlannerConfig())
    first, worst = True, np.inf
    while sim.ticks < 8.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(20.7 if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        sim.advance(3)
        s = float(generated_track.to_frenet(sim.x, sim.y)[0][0])
        if sim.ticks * DT_S >= 2.0:
            leader.speed_mps = max(2.7, leader.speed_mps - 11.0 * 3 * DT_S)
        follower.s_m = min(follower.s_m, s - 10.0)
        follower.speed_mps = sim.speed_mps
        worst = min(worst, leader.s_m - s - CAR_LENGTH_M)
    assert worst > 0.5


def test_a_change_turns_round_once_when_neither_way_is_safe(
    generated_track: Track, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Real map, lap 1005014 (rule-based-dqn): both ways out unsafe, each turn made the other
    # way look 1 m better, and the car swung between lanes 1 and 2 five times until the
    # straddle monitor flagged it. Stub: the decision's check passes; every later check says
    # the way the car is heading is unsafe and the other is less dangerous.
    controller = LaneChangeController(generated_track, AskOnce(Action.LEFT), PlannerConfig())
    real_assess = controller._assess
    checks: list[int] = []

    def assess(
        plan: LateralPlan, target: int, threshold_m: float, leaving: int | None = None
    ) -> Assessment:
        result = real_assess(plan, target, threshold_m, leaving)
        if not controller.lane_change_active or abs(controller._car.d - 6.0) < 1.0:
            return result  # the decision, and the first metre: let the change start
        checks.append(target)
        heading = target == controller._target_lane
        margin = -3.0 if heading else -1.0
        return replace(result, margin_m=margin, car_id=1, at_time_s=1.0, distance_m=1.0)

    monkeypatch.setattr(controller, "_assess", assess)
    sim = EgoSim.at(generated_track, 300.0, 6.0, [])
    first = True
    while sim.ticks < 6.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(20.0 if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        sim.advance(3)
    assert checks  # the stub was asked mid-change
    assert controller.stats.aborts == 1
    d = float(generated_track.to_frenet(sim.x, sim.y)[1][0])
    assert min(abs(d - 6.0), abs(d - 2.0)) < 0.5  # in a lane, not astride


@pytest.mark.parametrize("brake_after_s", [0.3, 0.8, 1.3])
@pytest.mark.parametrize("ticks", [1, 3])
def test_a_leader_braking_hard_in_the_target_lane_mid_change_is_not_hit(
    generated_track: Track, brake_after_s: float, ticks: int
) -> None:
    # Sweep lap random #10 (real map, dense, seed 4000010): mid-change to lane 0, a car 22 m
    # ahead there braked at about 11 m/s^2 from 21.8 to 3 m/s. The lateral plan used the
    # acceleration budget, so the path braked at 3 m/s^2, ramped in at the normal 3 m/s^3, and
    # followed the car at its current speed: the ego hit it. Now a hard-braking car is followed
    # to its rest point, urgent braking ramps at once, and braking frees its own room. A guard:
    # without the turn-round of that lap the old controller passed this too (its smallest gap
    # was 2.6 m against 4.7 m now at 22 m); the mechanism tests are in test_manoeuvre.py and
    # below.
    leader = Car(5, 322.0, 2.0, 21.8)
    sim = EgoSim.at(generated_track, 300.0, 6.0, [leader])
    controller = LaneChangeController(generated_track, AskOnce(Action.LEFT), PlannerConfig())
    first, worst, started_s = True, np.inf, None
    while sim.ticks < 8.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(19.7 if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        sim.advance(ticks)
        t = sim.ticks * DT_S
        if started_s is None and controller.lane_change_active:
            started_s = t
        if started_s is not None and t >= started_s + brake_after_s:
            leader.speed_mps = max(3.0, leader.speed_mps - 11.0 * ticks * DT_S)
        s, d = generated_track.to_frenet(sim.x, sim.y)
        if abs(leader.d_m - float(d[0])) < CAR_WIDTH_M:
            worst = min(worst, leader.s_m - float(s[0]) - CAR_LENGTH_M)
    assert started_s is not None  # the change was taken (the car was far enough ahead)
    assert worst > 0.5


def test_a_car_seen_braking_hard_is_followed_to_its_rest_point(generated_track: Track) -> None:
    # A car braking hard may go on braking to a stop (PROTOCOL.md §8); until it is seen to stop
    # braking, the controller follows its rest point too, as a car standing there.
    leader = Car(5, 325.0, 6.0, 20.0)
    sim = EgoSim.at(generated_track, 300.0, 6.0, [leader])
    controller = LaneChangeController(generated_track, KeepLanePolicy(), PlannerConfig())
    first, braking_seen = True, False
    while sim.ticks < 4.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(20.0 if first else None))
        first = False
        if sim.ticks * DT_S >= 2.0:
            leader.speed_mps = max(9.0, leader.speed_mps - 11.0 * DT_S)
        if leader.id in controller._braking:
            braking_seen = True
            car = next(c for c in controller.scene.cars if c.id == leader.id)  # type: ignore[union-attr]
            leaders = controller._leaders(controller._car.s, 0.0)
            rest_m = car.gap_m + car.speed_mps**2 / (2.0 * 13.0)
            assert any(v == 0.0 and abs(gap - rest_m) < 1e-9 for gap, v in leaders)
        sim.apply(control.next_x, control.next_y)
        sim.advance(1)
    assert braking_seen
    assert leader.id not in controller._braking  # it held 9 m/s for a while: not braking now
