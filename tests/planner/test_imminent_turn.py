"""Regression for random lap #63 of the soundness sweep (generated track, dense, 3 ticks a
frame, seed 7000063): mid-abort, a car from the far lane cut into the lane the way back headed
for, alongside and braking, and the ego side-swiped it.

Root cause: both ways out were "unsafe" by their worst margins over the 5 s horizon (the way
back -5.8 m, a car cutting in; going on -9.6 m, a held-up car behind at an assumed 60 MPH,
4.8 s away), and after one turn only a safe way was taken. Braking could not help: with the
whole 8 m/s^2 allowed from the abort on (no lateral budget taken) the lap still collided, 0.06 s
later; the cut-in car was alongside. Now a turn also flees a conflict predicted within 1 s for
a way whose first conflict is at least 1 s later (planner/lane_change_plan.py `sooner_danger`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_change_plan import MAX_TURNS, sooner_danger, take_other_way
from planner.lane_controller import LaneChangeController
from planner.lateral import LateralPlan
from planner.limits import DT_S, monitor_all_phases
from planner.manoeuvre import Assessment, assess
from planner.safety import EgoPrediction
from planner.scene import SceneCar
from planner.track import Track
from tests.planner.harness import AskOnce, Car, EgoSim

CAR_LENGTH_M = 4.47
CAR_WIDTH_M = 2.43


def _lap63_scene(
    track: Track, ticks: int, monkeypatch: pytest.MonkeyPatch, side: int = 1
) -> tuple[float, LaneChangeController, EgoSim]:
    """The lap's scene, scripted: (smallest bumper gap to the cut-in car while the two overlap
    laterally, the controller, the sim). The ego at 22 m/s changes from lane 1 to lane 2.
    Stub: past d 8.5, every check of the way into lane 2 gets the lap's verdict on it (unsafe,
    first conflict 4.5 s away: the lap's held-up car behind taken to speed up to 60 MPH), so
    the change aborts and going on stays "unsafe"; the way back is judged for real. A car 14 m
    ahead in lane 0 at our speed then brakes at 11 m/s^2 to 9.5 m/s and, 0.5 s after the
    abort, moves into lane 1 at 1.6 m/s (the ego is then over 3 m from lane 1's centre:
    traffic sees the lane free, PROTOCOL.md §8), speeding up again at 6 m/s^2 to 15 m/s.
    `side` -1: the mirror image (a change to lane 0, the car cutting in from lane 2)."""
    target = 1 + side
    cutter = Car(15, 314.0, 6.0 - 4.0 * side, 22.0)
    sim = EgoSim.at(track, 300.0, 6.0, [cutter])
    action = Action.RIGHT if side > 0 else Action.LEFT
    controller = LaneChangeController(track, AskOnce(action), PlannerConfig())
    real_assess = controller._assess

    def assess(
        plan: LateralPlan, lane: int, threshold_m: float, leaving: int | None = None
    ) -> Assessment:
        result = real_assess(plan, lane, threshold_m, leaving)
        past = (controller._car.d - 6.0) * side > 2.5
        if lane != target or not controller.lane_change_active or not past:
            return result
        late = 4.5
        return replace(
            result, margin_m=-5.0, car_id=13, at_time_s=late, distance_m=1.0, first_conflict_s=late
        )

    monkeypatch.setattr(controller, "_assess", assess)
    first, worst = True, np.inf
    aborted_at = None
    slowed = False
    while sim.ticks < 8.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(22.0 if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        sim.advance(ticks)
        t = sim.ticks * DT_S
        s_arr, d_arr = track.to_frenet(sim.x, sim.y)
        s, d = float(s_arr[0]), float(d_arr[0])
        if aborted_at is None and controller.stats.aborts:
            aborted_at = t
        if aborted_at is not None:
            if not slowed:
                cutter.speed_mps = max(9.5, cutter.speed_mps - 11.0 * ticks * DT_S)
                slowed = cutter.speed_mps <= 9.5
            else:
                cutter.speed_mps = min(15.0, cutter.speed_mps + 6.0 * ticks * DT_S)
            if t >= aborted_at + 0.5:
                step = 1.6 * ticks * DT_S
                cutter.d_m = (
                    min(6.0, cutter.d_m + step) if side > 0 else max(6.0, cutter.d_m - step)
                )
        if abs(cutter.d_m - d) < CAR_WIDTH_M:
            worst = min(worst, abs(cutter.s_m - s) - CAR_LENGTH_M)
    assert aborted_at is not None  # the scene played out
    return float(worst), controller, sim


@pytest.mark.parametrize("side", [1, -1])
@pytest.mark.parametrize("ticks", [1, 3])
def test_mid_abort_a_car_cutting_in_alongside_is_fled_by_the_other_way(
    generated_track: Track, ticks: int, side: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    worst, controller, sim = _lap63_scene(generated_track, ticks, monkeypatch, side)
    assert worst > 0.5
    assert controller.stats.aborts == 2  # the abort, then on again into the far lane
    assert controller.lane == 1 + side and not controller.lane_change_active
    report = monitor_all_phases(sim.visited_x, sim.visited_y, from_rest=False)
    assert report.accel_ok, report.max_accel_mps2
    assert report.jerk_ok, report.max_jerk_mps3
    _, d = generated_track.to_frenet(np.array(sim.visited_x), np.array(sim.visited_y))
    run = longest = 0
    for astride in ((d > 3.2) & (d < 4.8)) | ((d > 7.2) & (d < 8.8)):
        run = run + 1 if astride else 0
        longest = max(longest, run)
    assert longest <= 150  # the straddle monitor


def _verdict(margin_m: float, first_conflict_s: float) -> Assessment:
    return Assessment(margin_m, 1, 1.0, 1.0, 6.0, "nominal", 0, None, first_conflict_s)


def test_sooner_danger_flees_only_an_imminent_conflict_for_a_clearly_later_one() -> None:
    assert sooner_danger(_verdict(-9.6, 3.2), _verdict(-5.8, 0.6))  # lap 63 at t = 32.24 s
    assert not sooner_danger(_verdict(-9.6, 3.2), _verdict(-5.8, 1.5))  # not imminent
    assert not sooner_danger(_verdict(-9.6, 1.2), _verdict(-5.8, 0.6))  # not clearly later
    assert not sooner_danger(_verdict(-9.6, 3.2), _verdict(1.0, math.inf))  # heading is safe


def test_the_first_conflict_is_the_earliest_negative_margin() -> None:
    # A car 30 m ahead in our lane, stopped; the ego at 10 m/s straight on: the distance falls
    # below the 6.5 m threshold once the ego has driven 23.5 m, after 2.35 s.
    times = np.arange(51) * 0.1
    ego = EgoPrediction(times, 10.0 * times, np.full(51, 6.0))
    car = SceneCar(4, 1, 330.0, 6.0, 30.0, 0.0, -10.0)
    verdict = assess([("nominal", ego, np.full(51, 10.0))], [car], 6.5)
    assert verdict.first_conflict_s == pytest.approx(2.4)  # the first sample past 2.35 s
    assert verdict.at_time_s == pytest.approx(3.0)  # the worst moment (contact) is later
    clear = assess([("nominal", ego, np.full(51, 10.0))], [], 6.5)
    assert clear.first_conflict_s == math.inf


def test_a_flight_into_the_lane_the_car_is_still_in_is_not_bounded_by_the_turn_count() -> None:
    """Random lap 10000086 at t = 66.62 s: 3 turns made, heading into lane 1 with a conflict
    0.8 s away (a car cutting in alongside), the way back into lane 0 (the car still in it)
    first conflicting 3 s away. (The lap itself was replayed in closed loop until round
    fourteen, whose moving-off rule changed every lap from its first second: the replay no
    longer meets the scene, so this decision is what stays tested.)"""
    heading, back = _verdict(-6.0, 0.8), _verdict(-5.3, 3.0)
    assert take_other_way(back, heading, MAX_TURNS, into_own_lane=True)
    assert not take_other_way(back, heading, MAX_TURNS, into_own_lane=False)  # across a line
    assert take_other_way(back, heading, MAX_TURNS - 1, into_own_lane=False)
    # Without an imminent conflict, or with a way out no later, the count still binds.
    assert not take_other_way(back, _verdict(-6.0, 2.5), MAX_TURNS, into_own_lane=True)
    assert not take_other_way(_verdict(-5.3, 1.2), heading, MAX_TURNS, into_own_lane=True)
    # A safe way is always taken; the first turn may take a less dangerous one.
    assert take_other_way(_verdict(1.0, math.inf), heading, 10, into_own_lane=False)
    assert take_other_way(_verdict(-1.0, 0.9), _verdict(-6.0, 0.8), 0, into_own_lane=False)


def test_a_flight_never_turns_into_a_way_predicted_to_trip_the_straddle_monitor() -> None:
    """Random lap 14000040 at t = 265.94 s: heading into lane 1, a conflict 1 s away; the way
    back into lane 2 (the car still in it, but in the band) conflicts 5 s away and is predicted
    165 steps astride. Table II lap 1000003: the other way is predicted to stop mid-move."""
    heading = _verdict(-4.6, 1.0)
    back = replace(_verdict(-9.9, 5.0), straddle_steps=165)
    assert sooner_danger(back, heading)  # the flight's own rule would take it
    assert not take_other_way(back, heading, MAX_TURNS, into_own_lane=True)
    assert not take_other_way(back, heading, 1, into_own_lane=False)
    stops = replace(_verdict(-7.1, 1.6), straddle_steps=40, stops_at_m=3.4)
    assert not take_other_way(stops, replace(heading, first_conflict_s=0.5), 1, False)
    # At the monitor's limit (150 steps, not past it) the flight is still taken.
    at_limit = replace(back, straddle_steps=150)
    assert take_other_way(at_limit, heading, MAX_TURNS, into_own_lane=True)
    # When the way we head for trips the monitor too, the conflicts alone decide.
    astride = replace(heading, straddle_steps=170)
    assert take_other_way(back, astride, MAX_TURNS, into_own_lane=True)
