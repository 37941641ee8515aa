"""Traffic profiles and the model's constants (mock_sim.traffic re-exports them)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mock_sim import raycast

DT_S = 0.02
MPS_TO_MPH = 2.23693629
SENSE_TICKS = 10  # sensing/throttle cadence (0.2 s): a modelling choice for speed; the
# simulator senses every tick
SENSOR_AHEAD_M = raycast.SENSOR_AHEAD_M
RAY_LENGTH_M = raycast.RAY_LENGTH_M
HALF_LENGTH_M = raycast.HALF_LENGTH_M
HALF_WIDTH_M = 2.43 / 2.0
# Throttle 1 ~ this acceleration, brake 1 ~ this deceleration (WheelCollider, 2000 N m, 1000 kg:
# [UNCONF] values; with drag 0.1 they settle near 0.88 * MaxSpeed when unobstructed).
ACCEL_FULL_MPS2 = 8.0
BRAKE_FULL_MPS2 = 10.0
DRAG_PER_S = 0.1
PARKED_LENGTH_M = 1e12
SLACK_M = 8.0  # how far the ego may move before collision candidates are recomputed (about
# one 10-tick plan at full speed: one broad phase per plan)
LANE_CHANGE_RATE_MPS = 1.6  # lateral speed while changing lanes [UNCONF]
EGO_HALF_WIDTH_M = HALF_WIDTH_M + 0.5  # the ego's lateral band (it may be yawed)
FLOAT_SEARCH_CARS = 20  # below this many active cars the braking-rule search runs over floats
SORTED_SEARCH_CARS = 80  # from this many active cars the sorted band search is the cheaper one
FLOAT_LANE_CARS = 400  # below this many active cars the lane-change tests run over floats (they
# skip far bodies: cheaper than numpy up to 200 cars and beyond)
FLOAT_SPAWN_CARS = 400  # below this many other cars a spawn judges its spots over floats, lazily
SMALL_BRAKE_PAIRS = 24  # up to this many braking-rule pairs the caps are computed over floats
FEW_CROSSINGS = 4  # up to this many cars reaching a waypoint in a block are moved one by one

# Parking area of the first frame (PROTOCOL.md §3.1): cars 0, 1 and 11 as observed; the others
# on the line between car 1 and car 11.
_PARK_FIRST = ((775.99, 1421.6), (775.8, 1425.2))
_PARK_LAST = (762.1, 1441.7)


@dataclass(frozen=True)
class TrafficConfig:
    """A traffic profile. `udacity` is the faithful one; `dense` is harder."""

    name: str = "udacity"
    n_cars: int = 12
    check_frames: tuple[int, int] = (20, 60)  # Random.Range(20, 60): 20..59 ticks
    respawn_count: tuple[int, int] = (1, 4)  # Random.Range(1, 4): 1..3 cars
    max_distance_m: float = 200.0
    behind_offsets: tuple[int, ...] = (-3, -2)
    ahead_offsets: tuple[int, ...] = (4, 5)
    spawn_clearance_m: float = 6.0
    spawn_tries: int = 500
    lane_clear_gap_m: float = 20.0  # s gap to other cars for a lane to count as clear
    ego_clear_gap_m: float = 20.0  # s gap to the ego (its own test, d within 3 m)
    lane_clear_steps: int = 50
    lane_change_min_steps: int = 100
    waypoint_zone_m: float = 15.0
    min_change_speed_mph: float = 15.0
    spontaneous_lane_changes: bool = False  # a raycast miss counted as blocked (UNCONF)
    unit_bug: bool = True  # leader's m/s compared as MPH (CODE, derived)
    start: str = "parked"  # "parked" like the simulator, or "scattered" on the road


TRAFFIC_PROFILES: dict[str, TrafficConfig] = {
    "udacity": TrafficConfig(),
    "dense": TrafficConfig(
        name="dense",
        n_cars=24,
        check_frames=(10, 30),
        respawn_count=(2, 5),
        max_distance_m=150.0,
        behind_offsets=(-2, -1),
        ahead_offsets=(2, 3),
        lane_clear_gap_m=10.0,
        lane_clear_steps=20,
        lane_change_min_steps=60,
        waypoint_zone_m=30.0,
        spontaneous_lane_changes=True,
    ),
}


def traffic_config(traffic: str | TrafficConfig, n_cars: int | None = None) -> TrafficConfig:
    """Resolve a profile name (or config) and an optional car-count override."""
    if isinstance(traffic, TrafficConfig):
        config = traffic
    else:
        if traffic not in TRAFFIC_PROFILES:
            names = ", ".join(sorted(TRAFFIC_PROFILES))
            raise ValueError(f"unknown traffic profile {traffic!r} (choose from {names})")
        config = TRAFFIC_PROFILES[traffic]
    if n_cars is not None:
        if n_cars < 1:
            raise ValueError(f"n_cars must be >= 1, got {n_cars}")
        config = replace(config, n_cars=n_cars)
    return config


def parking_positions(n: int) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for i in range(n):
        if i < 2:
            x, y = _PARK_FIRST[i]
        else:
            t = (i - 1) / max(n - 2, 1) if n > 2 else 1.0
            x = _PARK_FIRST[1][0] + t * (_PARK_LAST[0] - _PARK_FIRST[1][0])
            y = _PARK_FIRST[1][1] + t * (_PARK_LAST[1] - _PARK_FIRST[1][1])
            if i == n - 1:
                x, y = _PARK_LAST
        xs.append(x)
        ys.append(y)
    return np.array(xs), np.array(ys)
