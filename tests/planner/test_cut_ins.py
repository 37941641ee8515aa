"""Cars of the far lane that may start cutting in before they see us (planner/cut_ins.py), and
the cut-in rule's reach (a car is followed only up to the lane it is moving to)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.actions import Action
from planner.config import PlannerConfig
from planner.cut_ins import TRAFFIC_LATERAL_MPS, potential_cut_ins
from planner.lane_controller import LaneChangeController
from planner.limits import DT_S
from planner.policies import KeepLanePolicy
from planner.scene import Scene, SceneCar
from planner.track import Track
from tests.planner.harness import AskOnce, Car, EgoSim, first_decision

CAR_LENGTH_M = 4.47
CAR_WIDTH_M = 2.43


def _scene(ego_d_m: float, cars: list[SceneCar]) -> Scene:
    return Scene(300.0, ego_d_m, 18.0, int(ego_d_m // 4), 1, False, tuple(cars), 6945.554)


def _car(car_id: int, gap_m: float, d_m: float, speed_mps: float = 16.0) -> SceneCar:
    return SceneCar(car_id, int(d_m // 4), 300.0 + gap_m, d_m, gap_m, speed_mps, 0.0)


def test_a_car_alongside_in_the_far_lane_may_start_into_the_lane_we_enter() -> None:
    far = _car(7, 3.0, 10.0)
    assert potential_cut_ins(_scene(2.0, [far]), 1, 2.0, {}) == {7: -TRAFFIC_LATERAL_MPS}
    lane0 = _car(8, -5.0, 2.0)  # from lane 2 into lane 1, lane 0 is the far lane
    assert potential_cut_ins(_scene(10.0, [lane0]), 1, 10.0, {}) == {8: TRAFFIC_LATERAL_MPS}


@pytest.mark.parametrize(
    ("why", "cars", "ego_d_m", "speeds"),
    [
        ("already moving in: its own speed is followed", [_car(7, 3.0, 9.4)], 2.0, {7: -1.6}),
        ("too slow to change lanes (15 MPH)", [_car(7, 3.0, 10.0, 6.0)], 2.0, {}),
        ("not settled in its lane", [_car(7, 3.0, 8.6)], 2.0, {}),
        ("the lane is not clear for it", [_car(7, 3.0, 10.0), _car(9, 8.0, 6.0)], 2.0, {}),
        ("it sees us: within 3 m of the centre and 20 m", [_car(7, 3.0, 10.0)], 3.2, {}),
        ("an edge lane has no far lane", [_car(7, 3.0, 6.0)], 6.0, {}),
    ],
)
def test_cars_that_cannot_start_now_are_not_counted(
    why: str, cars: list[SceneCar], ego_d_m: float, speeds: dict[int, float]
) -> None:
    target = 0 if why.startswith("an edge") else 1
    assert potential_cut_ins(_scene(ego_d_m, cars), target, ego_d_m, speeds) == {}, why


def test_a_car_just_arrived_from_the_target_lane_may_turn_back() -> None:
    # Adversarial 8500023 (dense): it still showed +1.6 m/s from its change into lane 2.
    arrived = _car(16, 0.5, 10.0)
    assert potential_cut_ins(_scene(2.0, [arrived]), 1, 2.0, {16: 1.6}) == {16: -2.0}


def test_seen_but_far_it_may_still_start() -> None:
    far_off = _car(7, 35.0, 10.0)
    assert 7 in potential_cut_ins(_scene(3.2, [far_off]), 1, 3.2, {})


def test_a_change_beside_a_far_lane_car_that_may_cut_in_is_refused(
    generated_track: Track,
) -> None:
    # Lap rule-based-dqn 1006002 (real map, dense): from lane 0 to lane 1 with a car 7 m
    # ahead in lane 2, which moved into lane 1 as we did (it did not see us at d < 3).
    cars = [Car(15, 307.0, 10.0, 16.0)]
    decision = first_decision(generated_track, 2.0, 18.0, cars, Action.RIGHT)
    assert decision.vetoed and "car 15" in decision.veto_reason
    assert "may cut in" in decision.veto_reason


def test_a_car_crossing_into_the_middle_lane_is_no_cut_in_for_the_far_lane(
    generated_track: Track,
) -> None:
    # Lap rule-based 1006003 (real map, dense): in lane 2, the ego braked to a stop for a
    # car crossing from lane 0 to lane 1 ahead (its d extrapolated 2 s went past lane 1's
    # centre), and the restart from rest flagged max_accel.
    crossing = Car(14, 308.0, 4.0, 6.0)
    sim = EgoSim.at(generated_track, 300.0, 10.0, [crossing])
    controller = LaneChangeController(generated_track, KeepLanePolicy(), PlannerConfig())
    first, slowest = True, np.inf
    while sim.ticks < 3.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(12.0 if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        sim.advance(1)
        crossing.d_m = min(6.0, crossing.d_m + 1.9 * DT_S)
        if sim.ticks > 10:
            slowest = min(slowest, sim.speed_mps)
    assert slowest > 10.0


@settings(max_examples=25, deadline=None)
@given(
    gap_m=st.floats(-40.0, 40.0),
    car_mps=st.floats(14.0, 24.0),
    delay_s=st.floats(0.0, 2.0),
    ticks=st.sampled_from([1, 3]),
)
def test_a_far_lane_car_that_starts_cutting_in_before_it_sees_us_is_never_hit(
    generated_track: Track, gap_m: float, car_mps: float, delay_s: float, ticks: int
) -> None:
    # The ego (lane 0, 18 m/s) asks for lane 1; a car of lane 2 starts into lane 1 after
    # delay_s, if by then it still does not see us (§8: our d more than 3 m from lane 1's
    # centre), at the traffic's 1.6 m/s. Whether the change is refused or taken, and however
    # it goes on (turned back or not), the two never touch. A guard: the controller before the
    # rule passed it too (its re-checks see the car once it moves, and in this scene it can
    # still get out of the way); the rule's own scene is the test above.
    car = Car(9, 300.0 + gap_m, 10.0, car_mps)
    sim = EgoSim.at(generated_track, 300.0, 2.0, [car])
    controller = LaneChangeController(generated_track, AskOnce(Action.RIGHT), PlannerConfig())
    first, started, worst = True, False, np.inf
    while sim.ticks < 7.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(18.0 if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        for _ in range(ticks):
            sim.advance(1)
            s, d = generated_track.to_frenet(sim.x, sim.y)
            ego_s, ego_d = float(s[0]), float(d[0])
            if not started and sim.ticks * DT_S >= delay_s and abs(ego_d - 6.0) > 3.0:
                started = True
            if started:
                car.d_m = max(6.0, car.d_m - 1.6 * DT_S)
            if abs(car.d_m - ego_d) < CAR_WIDTH_M:
                worst = min(worst, abs(car.s_m - ego_s) - CAR_LENGTH_M)
    assert worst > 0.0
