"""Any scene and any number of consumed points give a path the simulator's monitors accept.

Property test over random traffic (placements, speeds, cars driving through the ego and then
"cutting in" right ahead), random start speed and lane, 1 to 15 points consumed per cycle in
random patterns, and random lane-change requests with and without the safety check. The
visited positions are rounded as the simulator stores them, then measured with the planner's
copy of the simulator's formulas (planner/limits.py) at every window phase.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from planner.config import PlannerConfig
from planner.lane_controller import LaneChangeController
from planner.limits import MAX_STEP_M, monitor_all_phases
from planner.policies import RandomPolicy
from planner.track import Track
from tests.planner.harness import Car, EgoSim, drive

car_strategy = st.tuples(
    st.integers(0, 2),  # lane
    st.floats(-80.0, 120.0),  # gap, m
    st.floats(6.0, 27.0),  # speed, m/s
)

scene_strategy = st.fixed_dictionaries(
    {
        "u": st.floats(0.0, 1.0),
        "lane": st.integers(0, 2),
        "v0": st.one_of(st.just(0.0), st.floats(5.0, 22.1)),
        "cars": st.lists(car_strategy, max_size=8),
        "consumed": st.lists(st.integers(1, 15), min_size=1, max_size=5),
        "seed": st.integers(0, 2**16),
        "safety": st.booleans(),
    }
)


def _check(track: Track, scene: dict) -> None:
    s0 = scene["u"] * track.max_s
    d0 = 2.0 + 4.0 * scene["lane"]
    cars = [
        Car(i, s0 + gap, 2.0 + 4.0 * lane, v)
        for i, (lane, gap, v) in enumerate(scene["cars"])
        if not (lane == scene["lane"] and abs(gap) < 12.0)
    ]
    sim = EgoSim.at(track, s0, d0, cars)
    controller = LaneChangeController(
        track, RandomPolicy(scene["seed"]), PlannerConfig(), safety_check=scene["safety"]
    )
    drive(controller, sim, 10.0, scene["consumed"], start_speed_mps=scene["v0"])
    report = monitor_all_phases(sim.visited_x, sim.visited_y, from_rest=scene["v0"] == 0.0)
    assert report.max_step_m <= MAX_STEP_M, report
    assert report.accel_ok, report.max_accel_mps2
    assert report.jerk_ok, report.max_jerk_mps3
    # Lane limits on our frame: never outside 0.8..11.2, never straddling for 3 s.
    _, d = track.to_frenet(np.array(sim.visited_x), np.array(sim.visited_y))
    assert d.min() > 0.8 and d.max() < 11.2
    straddle = ((d > 3.2) & (d < 4.8)) | ((d > 7.2) & (d < 8.8))
    run = longest = 0
    for flag in straddle:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    assert longest <= 150


# Shrunk failures, always run: a change started (unchecked) into a car alongside made the ego
# brake to a stop astride the lane line (straddle 159 steps), and the last millimetre steps of
# the stop read as 7 m/s² of curvature through the simulator's rounding (10.84 m/s² in all).
STOP_ASTRIDE_REAL = {
    "u": 0.0,
    "lane": 2,
    "v0": 0.0,
    "cars": [(1, 0.0, 6.0)],
    "consumed": [6],
    "seed": 180,
    "safety": False,
}
STOP_ASTRIDE_GENERATED = {
    "u": 0.75,
    "lane": 1,
    "v0": 0.0,
    "cars": [(0, 0.0, 6.0)],
    "consumed": [1],
    "seed": 26,
    "safety": False,
}
# An unchecked change toward a car alongside, slowed to 2 m/s astride, turned back; the way
# back, sized for 5 m/s, was driven at 7 m/s as the car sped up: 11.4 m/s² (now the speed is
# capped by the plan's own curvature until the move is done).
WAY_BACK_SPED_UP_REAL = {
    "u": 0.0,
    "safety": False,
    "consumed": [7],
    "cars": [(0, -68.07976038162288, 19.328009819484173), (1, 0.0, 7.0)],
    "v0": 0.0,
    "seed": 65536,
    "lane": 0,
}


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=scene_strategy)
@example(scene=STOP_ASTRIDE_GENERATED)
def test_any_scene_within_limits_generated(generated_track: Track, scene: dict) -> None:
    _check(generated_track, scene)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=scene_strategy)
@example(scene=STOP_ASTRIDE_GENERATED)
@example(scene=WAY_BACK_SPED_UP_REAL)
def test_any_scene_within_limits_real(real_track: Track, scene: dict) -> None:
    _check(real_track, scene)


def test_stop_astride_real_straddle(real_track: Track) -> None:
    # Acceleration: the stop snap in speed_profile. Straddle: the straddle rule (planner/
    # manoeuvre.py) refuses or turns back a change predicted to stop astride, unchecked or not.
    _check(real_track, STOP_ASTRIDE_REAL)
