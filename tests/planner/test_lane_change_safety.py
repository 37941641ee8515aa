"""Regressions for collisions under the safety check (random policy, evaluation seed 1000019).

Root causes: (1) the lateral plan is in s, so hard braking mid-change stretched it in time and
the ego lingered across the lane line at walking pace (straddle monitor, rear-ended by traffic
that cannot see a straddling car); (2) the check ran once, on cars keeping their d, so a car
cutting into the target lane (from either side) during the change was never seen.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.lateral import LateralPlan
from planner.safety import cars_to_check, check_lane_change, lateral_destination_m, predict_ego
from planner.scene import Scene, SceneCar


def _scene(cars: list[SceneCar]) -> Scene:
    return Scene(100.0, 2.0, 20.0, 0, 0, False, tuple(cars), 7000.0)


def test_a_car_cutting_into_the_target_lane_vetoes_the_change() -> None:
    # Ego lane 0 -> 1 at 20 m/s; a car in lane 2 level with us, moving left at 1.6 m/s.
    plan = LateralPlan.between(100.0, 2.0, 0.0, 0.0, 150.0, 6.0)
    times = np.arange(0, 251) * 0.02
    ego = predict_ego(plan, 100.0, times, 20.0 * times)
    car = SceneCar(8, 2, 102.0, 10.0, 2.0, 20.0, 0.0)
    assert cars_to_check(_scene([car]), 1, 3.0) == []  # keeping its d it is not in the way
    speeds = {8: -1.6}
    assert cars_to_check(_scene([car]), 1, 3.0, speeds) == [car]
    assert not check_lane_change(ego, [car], 10.0, speeds).safe
    assert lateral_destination_m(10.0, -1.6) == 6.0
    assert lateral_destination_m(10.0, 0.1) == 10.0


@pytest.mark.slow
def test_random_policy_lap_1000019_has_no_incident() -> None:
    # The exact lap of `lanechange evaluate` that had 2 collisions and 1 out_of_lane.
    from agent.rollout import run_lap, total_incidents

    lap = run_lap("random", None, "udacity", 1000019, 3)
    assert lap["completed_lap"]
    assert total_incidents(lap) == 0, lap["incidents"]
