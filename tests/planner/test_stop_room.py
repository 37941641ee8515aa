"""The start rule for a change behind a car that may brake fully (planner/stop_room.py).

Sweep laps adversarial 7000062 and 7000098 (dense traffic): the change was taken a few metres
behind a faster car in the target lane, which the distance check passed (the gap was
opening); mid-change that car braked at about 11 m/s^2 for a slow car ahead of it (PROTOCOL.md
§8), and the ego, its braking capped by the lateral plan, could not stop.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_controller import LaneChangeController
from planner.limits import DT_S
from planner.scene import SceneCar
from planner.stop_room import (
    HARDEST_BRAKE_MPS2,
    brake_trigger,
    braked_speed_mps,
    braking_car_offsets_m,
    equivalent_leader,
    stop_margin_m,
    trigger_range_m,
)
from planner.track import Track
from tests.planner.harness import AskOnce, Car, EgoSim, first_decision


def _car(car_id: int, gap_m: float, d_m: float, speed_mps: float) -> SceneCar:
    return SceneCar(car_id, int(d_m // 4), 300.0 + gap_m, d_m, gap_m, speed_mps, 0.0)


def test_the_trigger_range_is_the_raycast_avoidance_range_at_60_mph() -> None:
    # (60 - 10) / 2 = 25 m from the sensor 2.03 m ahead to the rear box 2.39 m behind.
    assert abs(trigger_range_m(10.0) - (25.0 + 2.03 + 2.39)) < 0.01
    assert abs(trigger_range_m(70.0) - (2.03 + 2.39)) < 0.01  # a faster car: only contact


def test_a_car_brakes_fully_only_for_a_car_close_ahead_in_its_way() -> None:
    car = _car(1, 10.0, 2.0, 20.0)
    slow_close = _car(2, 30.0, 2.0, 9.0)  # 20 m ahead of it, in its lane
    assert brake_trigger(car, [car, slow_close], {}, 3.0) == slow_close
    fast_far = _car(3, 80.0, 2.0, 22.0)  # 70 m ahead, faster: never within range
    assert brake_trigger(car, [car, fast_far], {}, 3.0) is None
    beside = _car(4, 30.0, 6.0, 9.0)  # in the next lane, not moving over
    assert brake_trigger(car, [car, beside], {}, 3.0) is None
    assert brake_trigger(car, [car, beside], {4: -1.6}, 3.0) == beside  # cutting in
    behind = _car(5, 5.0, 2.0, 5.0)  # behind it: not its leader
    assert brake_trigger(car, [car, behind], {}, 3.0) is None
    # 60 m ahead at 12 m/s against its 20 m/s: within 24 + 4.4 m after 4 s, not after 1 s.
    closing = _car(6, 70.0, 2.0, 12.0)
    assert brake_trigger(car, [car, closing], {}, 4.0) == closing
    assert brake_trigger(car, [car, closing], {}, 1.0) is None


def test_a_car_brakes_toward_45_percent_of_its_trigger_or_to_rest() -> None:
    trigger = _car(2, 30.0, 2.0, 10.0)
    assert abs(braked_speed_mps(trigger, False) - 4.4704) < 1e-9
    assert braked_speed_mps(trigger, True) == 0.0


@given(
    gap=st.floats(5.0, 80.0),
    speed=st.floats(0.0, 27.0),
    floor=st.floats(0.0, 27.0),
)
def test_the_equivalent_leader_is_where_the_braking_car_goes_on(
    gap: float, speed: float, floor: float
) -> None:
    """Once braked to its floor, the car is where the constant-speed car the controller
    follows is; before, it is behind it (the ego's stop is judged on the true motion)."""
    times = np.linspace(0.0, 6.0, 61)
    true = braking_car_offsets_m(gap, speed, floor, times)
    gap_eq, v_eq = equivalent_leader(gap, speed, floor)
    follow = gap_eq + v_eq * times
    t_b = max(0.0, speed - floor) / HARDEST_BRAKE_MPS2
    done = times >= t_b
    assert np.allclose(true[done], follow[done], atol=1e-6)
    assert np.all(true <= follow + 1e-6)
    assert np.all(np.diff(true) >= -1e-9)  # never backwards


def test_the_stop_margin_is_the_smallest_gap_beyond_a_car_length() -> None:
    times = np.linspace(0.0, 3.0, 31)
    standing = np.zeros_like(times)  # the ego stopped where it is
    margin, _, first = stop_margin_m(20.0, 0.0, 0.0, times, standing, 5.0)
    assert abs(margin - 14.0) < 1e-9 and first == np.inf  # 20 - 5 - 1
    driving_on = 20.0 * times  # the ego at 20 m/s behind a car braking to rest from 20 m/s
    margin, at, first = stop_margin_m(20.0, 20.0, 0.0, times, driving_on, 5.0)
    assert margin < 0.0 and 0.0 < first <= at


def _decide_left(track: Track, cars: list[Car]) -> tuple[bool, str]:
    decision = first_decision(track, 6.0, 20.0, cars, Action.LEFT)
    return decision.vetoed, decision.veto_reason


def test_a_change_needs_room_to_stop_behind_a_car_that_may_brake_fully(
    generated_track: Track,
) -> None:
    # Lap 7000062's scene: 9.3 m behind a faster car in the target lane, a slow car ahead of
    # that one (it will brake fully for it).
    leader, slow = Car(5, 309.3, 2.0, 21.0), Car(6, 326.0, 2.0, 9.0)
    vetoed, reason = _decide_left(generated_track, [leader, slow])
    assert vetoed and "no room to stop" in reason and "car 5" in reason


def test_a_change_behind_a_car_with_nothing_to_brake_for_is_not_refused_by_the_rule(
    generated_track: Track,
) -> None:
    # The same car, with no car ahead of it: it has no reason to brake fully.
    _, reason = _decide_left(generated_track, [Car(5, 309.3, 2.0, 21.0)])
    assert "no room to stop" not in reason


def test_a_change_far_enough_behind_a_car_that_may_brake_is_taken(
    generated_track: Track,
) -> None:
    leader, slow = Car(5, 345.0, 2.0, 21.0), Car(6, 362.0, 2.0, 9.0)
    vetoed, reason = _decide_left(generated_track, [leader, slow])
    assert not vetoed, reason


def test_a_way_back_needs_room_to_stop_too(generated_track: Track) -> None:
    # Sweep lap adversarial 9000007 (generated, dense): mid-change from lane 0 to lane 1 the
    # ego turned back toward lane 0, 19 m behind a car whose leader there was 19 m further
    # and 12 m/s slower; that car braked at 11 m/s^2 and the ego, braking at 3 m/s^2 on the
    # way back, hit it. The way back is judged by its room to stop like a change.
    ahead, slow = Car(12, 319.0, 2.0, 22.7), Car(1, 338.0, 2.0, 10.0)
    sim = EgoSim.at(generated_track, 300.0, 2.0, [ahead, slow])
    controller = LaneChangeController(generated_track, AskOnce(Action.RIGHT), PlannerConfig())
    first = True
    while sim.ticks < 5.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(21.5 if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        sim.advance(1)
        if controller.lane_change_active and controller._car.d > 3.2:
            break
    assert controller.lane_change_active and controller.target_lane == 1
    # Keep the scene of the lap: the car ahead 19 m on, its slow leader 19 m further.
    for car, gap in ((ahead, 19.0), (slow, 38.0)):
        car.s_m = controller._car.s + gap
    controller.on_telemetry(sim.telemetry())
    back = controller._lane_change_plan(0, min_duration_s=1.5)
    verdict = controller._assess(back, 0, PlannerConfig().abort_distance_m, leaving=1)
    assert not verdict.safe and verdict.car_id == 12
    assert "no room to stop if it brakes fully for car 1" in verdict.reason()
