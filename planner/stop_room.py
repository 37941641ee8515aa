"""Room to stop: may a lane change start (or a way back be taken) behind a car ahead that could
brake as hard as a simulator car can?

Mid-change the ego cannot brake as hard as in its lane: the lateral plan uses most of the
acceleration budget (planner/speed.py), so a car ahead in the target lane that brakes fully
while we cross can be too close to stop for. PROTOCOL.md §8 says when a traffic car brakes
fully: when its forward raycast hits a car within (MaxSpeed_MPH - v_lead_mps) / 2 m, it brakes
toward 45 % of that car's speed (a unit bug). So a car ahead may brake fully during our change
only if a car ahead of it, in its lane or moving into it, comes within that range; we take
the worst max speed (60 MPH) and the car ahead at its own speed. For such a car the change
needs the ego, reacting after STOP_REACTION_S and braking as the path allows, to stay behind
it while it brakes at a simulator car's hardest braking toward the speed it would brake to.

Pure functions; planner/ego_prediction.py (`stop_risk`) builds the ego's braking profile and
judges each car ahead, for every move of planner/lane_controller.py.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from planner.safety import lateral_destination_m
from planner.scene import SceneCar

FloatArray = NDArray[np.float64]
MPH_TO_MPS = 0.44704

# A simulator car's hardest braking: full brake 10 m/s^2 plus drag (mock_sim.traffic_safety).
HARDEST_BRAKE_MPS2 = 13.0
TRAFFIC_MAX_SPEED_MPH = 60.0  # PROTOCOL.md §8: max speeds 40-60 MPH
RAYCAST_HALF_WIDTH_M = 1.5  # |d difference| under which a traffic car's ray hits another car
SENSOR_AHEAD_M = 2.03  # the raycast starts this far ahead of the car's centre
REAR_OVERHANG_M = 4.47 / 2.0 + 0.157  # a car's box ends this far behind its reported centre
# Seeing a car brake takes the traffic history's 0.2 s window (up to twice, by its phase), and
# the 6 kept points (0.12 s) are driven before new braking starts.
STOP_REACTION_S = 0.4
STOP_MARGIN_M = 1.0  # centre to centre, beyond the car length, left after such a stop


def trigger_range_m(leader_speed_mps: float) -> float:
    """Centre-to-centre distance under which a traffic car brakes fully for a car ahead of it:
    the raycast's avoidance range at the worst max speed, from the sensor to the rear box."""
    avoid = max(0.0, (TRAFFIC_MAX_SPEED_MPH - leader_speed_mps) / 2.0)
    return avoid + SENSOR_AHEAD_M + REAR_OVERHANG_M


def brake_trigger(
    car: SceneCar,
    cars: Sequence[SceneCar],
    lateral_speeds: Mapping[int, float],
    horizon_s: float,
) -> SceneCar | None:
    """A car ahead of `car` (in its lane, or moving into it) that comes within its trigger
    range over `horizon_s`, both at their own speed; None when none does."""
    for other in cars:
        ahead_m = other.gap_m - car.gap_m
        if other.id == car.id or ahead_m <= 0.0:
            continue
        d_dest = lateral_destination_m(other.d_m, lateral_speeds.get(other.id, 0.0))
        in_its_way = (
            abs(other.d_m - car.d_m) < RAYCAST_HALF_WIDTH_M
            or abs(d_dest - car.d_m) < RAYCAST_HALF_WIDTH_M
        )
        if not in_its_way:
            continue
        closing_mps = car.speed_mps - other.speed_mps
        closest_m = ahead_m - max(0.0, closing_mps) * horizon_s
        if closest_m < trigger_range_m(other.speed_mps):
            return other
    return None


def braked_speed_mps(trigger: SceneCar, trigger_braking: bool) -> float:
    """The speed a car braking for `trigger` brakes toward: 45 % of the trigger's (its m/s read
    as MPH, PROTOCOL.md §8), or rest when the trigger itself is braking hard."""
    return 0.0 if trigger_braking else trigger.speed_mps * MPH_TO_MPS


def equivalent_leader(gap_m: float, speed_mps: float, floor_mps: float) -> tuple[float, float]:
    """(gap, speed) of a constant-speed car that ends where a car braking from `speed_mps` to
    `floor_mps` at HARDEST_BRAKE_MPS2 goes on at `floor_mps`: what the speed controller
    follows (a car at rest at its rest point when the floor is 0)."""
    slowing = max(0.0, speed_mps - floor_mps)
    return gap_m + slowing * slowing / (2.0 * HARDEST_BRAKE_MPS2), min(speed_mps, floor_mps)


def braking_car_offsets_m(
    gap_m: float, speed_mps: float, floor_mps: float, times_s: FloatArray
) -> FloatArray:
    """Where a car `gap_m` ahead, braking now at HARDEST_BRAKE_MPS2 down to `floor_mps` and
    then holding it, is at each time."""
    floor = min(speed_mps, floor_mps)
    t_b = (speed_mps - floor) / HARDEST_BRAKE_MPS2
    t = np.minimum(times_s, t_b)
    braking = speed_mps * t - 0.5 * HARDEST_BRAKE_MPS2 * t * t
    out: FloatArray = gap_m + braking + floor * (times_s - t)
    return out


def stop_margin_m(
    gap_m: float,
    speed_mps: float,
    floor_mps: float,
    times_s: FloatArray,
    ego_ds_m: FloatArray,
    length_m: float,
    side_by_side: NDArray[np.bool_] | None = None,
) -> tuple[float, float, float]:
    """(smallest centre gap minus `length_m` and STOP_MARGIN_M, its time, the first time it
    is below zero or inf) between the ego driving `ego_ds_m` and the car ahead braking to
    `floor_mps`, at the times the two overlap laterally (`side_by_side`; all if None): a
    negative margin, no room to stop."""
    along = braking_car_offsets_m(gap_m, speed_mps, floor_mps, times_s) - ego_ds_m
    margins = along - length_m - STOP_MARGIN_M
    if side_by_side is not None:
        margins = np.where(side_by_side, margins, np.inf)
    k = int(np.argmin(margins))
    short = margins < 0.0
    first = float(times_s[int(np.argmax(short))]) if short.any() else float("inf")
    return float(margins[k]), float(times_s[k]), first
