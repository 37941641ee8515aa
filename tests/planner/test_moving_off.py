"""Moving off from rest: the planned speed is 0 or at least MIN_MOVING_MPS, never a crawl.

Sweep lap adversarial 15000010 (real map, dense traffic, 1 tick a frame): the ego braked to a
stop and at once moved off again at the jerk-limited rate, planning steps of 0.02-1 mm. The
simulator keeps 7 significant digits of each coordinate (1 mm above 1000 m) and trims the
path to the point after the closest one, so the car moved in 1 mm jumps off its heading, and
its acceleration monitor, which reads curvature from three consecutive positions, flagged
10.1 m/s^2 (planner/speed.py `MIN_MOVING_MPS`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mock_sim.api import MockSim
from planner.config import PlannerConfig
from planner.speed import (
    DT_S,
    MIN_MOVING_MPS,
    _profile_kernel,
    profile_constants,
    speed_profile,
)

# (gap centre to centre in m, speed in m/s) of the car ahead: none, stopped, crawling, leaving.
LEADERS = [[], [(8.5, 0.0)], [(9.0, 0.1)], [(8.0, 1.5)], [(30.0, 3.3)]]


@pytest.mark.parametrize("leaders", LEADERS)
@pytest.mark.parametrize("v0", [0.0, 0.05, 0.2, 0.7, 3.0])
@pytest.mark.parametrize("a0", [-3.0, -1.0, 0.0, 0.5])
@pytest.mark.parametrize("step_s", [0.02, 0.1])
def test_a_planned_speed_is_zero_or_at_least_the_moving_minimum(
    leaders: list[tuple[float, float]], v0: float, a0: float, step_s: float
) -> None:
    config = PlannerConfig()
    v, _, dist = speed_profile(v0, a0, 150, leaders, 22.0, config, step_s=step_s)
    moving = v[v > 0.0]
    assert (moving >= MIN_MOVING_MPS).all(), v
    assert (np.diff(dist) >= 0.0).all()  # never backwards
    # The compiled kernel and its Python source agree on the new branch too.
    gaps = np.array([g for g, _ in leaders], dtype=np.float64)
    speeds = np.array([s for _, s in leaders], dtype=np.float64)
    args = (v0, a0, 150, gaps, speeds, 22.0, 0.0, False, step_s, -3.0)
    constants = profile_constants(config, step_s)
    compiled = _profile_kernel(*args, *constants)
    interpreted = _profile_kernel.py_func(*args, *constants)
    assert all(x.tobytes() == y.tobytes() for x, y in zip(compiled, interpreted, strict=True))


def test_the_stop_and_start_of_lap_15000010_moves_off_at_the_minimum() -> None:
    # Its plan at t = 74.2 s: 0.7 m/s, braking at 3 m/s^2 for a reason that had gone, so the
    # jerk limit carried the braking down to rest before the acceleration turned.
    v, _, _ = speed_profile(0.7, -3.0, 40, [], 22.0, PlannerConfig())
    stop = int(np.argmin(v))
    assert v[stop] == 0.0
    assert v[stop + 1] == MIN_MOVING_MPS
    assert (np.diff(v[stop + 1 :]) >= 0.0).all()


def test_a_speed_cap_below_the_moving_minimum_stays_at_rest() -> None:
    v, _, dist = speed_profile(0.0, 0.0, 50, [], 0.1, PlannerConfig())
    assert (v == 0.0).all() and (dist == 0.0).all()


def _measured_accel(x0: float, y0: float, heading_rad: float, v0: float, lead_in: int) -> float:
    """The mock simulator's acceleration monitor (its peak) over a stop and start planned by
    speed_profile from (v0, -3 m/s^2) on a straight line through (x0, y0) at heading_rad:
    `lead_in` ticks at v0 first (so the stop falls anywhere in a 10-tick window), then each
    tick the next 50 planned points are sent, as a planner re-sends its path."""
    _, _, dist = speed_profile(v0, -3.0, 150, [], 22.0, PlannerConfig())
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    step = v0 * DT_S
    along = [step * (k - lead_in) for k in range(lead_in + 1)] + [float(d) for d in dist]
    xs = [x0 + c * a for a in along]
    ys = [y0 + s * a for a in along]
    sim = MockSim(None, "udacity", 0, n_cars=1, start="parked")
    world = sim.world
    world.x, world.y, world.yaw_rad = xs[0], ys[0], heading_rad
    world.monitor.prev_mean_speed = v0  # as if it had been driving at v0
    for k in range(1, len(xs) - 55):
        sim.apply_control(xs[k : k + 50], ys[k : k + 50])
        sim.advance(1)
    return world.monitor.max_accel_seen


def test_the_simulator_measures_a_stop_and_start_as_a_gentle_one() -> None:
    # The lap's place (both coordinates above 1000 m: 1 mm rounding), every heading. Creeping
    # off, the worst window read 7.0 m/s^2 here (10.1 in the lap); about 2-4 is the noise of
    # the 7-digit rounding at any speed.
    worst = max(
        _measured_accel(1940.9673, 1162.7282, math.radians(heading), v0, lead_in)
        for heading in range(0, 360, 15)
        for v0 in (0.7, 1.0)
        for lead_in in (0, 3, 6)
    )
    assert worst < 6.0
