"""The rule-based constraint: never approve a change whose predicted gap is below the threshold."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_controller import LaneChangeController
from planner.lateral import LateralPlan
from planner.safety import check_lane_change, predict_ego
from planner.scene import SceneCar
from planner.track import Track
from tests.planner.harness import Car, EgoSim, drive

cars_strategy = st.lists(
    st.tuples(st.floats(-60.0, 80.0), st.floats(-1.0, 13.0), st.floats(0.0, 30.0)),
    max_size=6,
)


@settings(max_examples=300, deadline=None)
@given(
    cars=cars_strategy,
    v=st.floats(0.0, 22.0),
    d0=st.sampled_from([2.0, 6.0, 10.0]),
    d1=st.sampled_from([2.0, 6.0, 10.0]),
    length=st.floats(15.0, 80.0),
    threshold=st.floats(2.0, 15.0),
)
def test_verdict_matches_a_brute_force_distance_check(
    cars: list[tuple[float, float, float]],
    v: float,
    d0: float,
    d1: float,
    length: float,
    threshold: float,
) -> None:
    plan = LateralPlan.between(100.0, d0, 0.0, 0.0, 100.0 + length, d1)
    times = np.arange(0, 251) * 0.02
    ego = predict_ego(plan, 100.0, times, v * times)
    scene_cars = [SceneCar(i, 1, 0.0, d, g, sp, sp - v) for i, (g, d, sp) in enumerate(cars)]
    verdict = check_lane_change(ego, scene_cars, threshold)
    # Brute force, one car and one moment at a time.
    closest = math.inf
    for car in scene_cars:
        for t, ds, d in zip(ego.times_s, ego.ds_m, ego.d_m, strict=True):
            gap = car.gap_m + car.speed_mps * t - ds
            closest = min(closest, math.hypot(gap, car.d_m - d))
    assert verdict.safe == (closest >= threshold)
    if verdict.safe:
        assert verdict.min_distance_m >= threshold
    else:
        assert verdict.min_distance_m < threshold and verdict.reason


def _controller_beside(track: Track, safety: bool, car_gap_m: float) -> LaneChangeController:
    """Ego in lane 1 at 20 m/s with a car in lane 0 at the given gap, same speed."""
    sim = EgoSim.at(track, 500.0, 6.0, [Car(0, 500.0 + car_gap_m, 2.0, 20.0)])
    controller = LaneChangeController(track, _Always(Action.KEEP), PlannerConfig(), safety)
    drive(controller, sim, 2.0, 1, start_speed_mps=20.0)
    controller.observe(sim.telemetry())
    controller.plan(Action.LEFT)
    return controller


class _Always:
    def __init__(self, action: Action) -> None:
        self.action = action

    def act(self, scene: object) -> Action:
        return self.action


def test_controller_vetoes_a_change_into_a_car_and_counts_it(generated_track: Track) -> None:
    c = _controller_beside(generated_track, True, 2.0)
    assert c.last_decision is not None
    assert c.last_decision.vetoed and c.last_decision.action_taken == Action.KEEP
    assert "car 0" in c.last_decision.veto_reason
    assert c.stats.vetoes == 1 and c.stats.lane_changes == 0
    assert not c.lane_change_active


def test_controller_without_safety_check_starts_the_change(generated_track: Track) -> None:
    c = _controller_beside(generated_track, False, 2.0)
    assert c.last_decision is not None and not c.last_decision.vetoed
    assert c.last_decision.action_taken == Action.LEFT
    assert c.lane_change_active and c.target_lane == 0 and c.stats.vetoes == 0


def test_controller_approves_a_change_into_a_free_lane(generated_track: Track) -> None:
    c = _controller_beside(generated_track, True, 60.0)
    assert c.last_decision is not None and c.last_decision.action_taken == Action.LEFT
