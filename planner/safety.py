"""The paper's rule-based constraint: veto a lane change whose predicted trajectory comes too close.

The ego's predicted trajectory is the planned one: the lateral plan the change would follow,
driven with the speed the longitudinal controller would plan (following the cars ahead in both
lanes); every car near the target lane is predicted at constant speed, keeping its d, or,
when its lateral speed is known and it is changing lanes, moving at that speed to the next
lane centre in its direction (a car cutting into the target lane is seen before it gets there).
If at any sampled moment over the horizon the distance between the two (in the road frame:
along-track and lateral) is below the threshold, the change is unsafe. Pure functions: the
controller decides what to do with the verdict (cancel and keep the lane, count, log).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numba
import numpy as np
from numba.extending import register_jitable
from numpy.typing import NDArray

from planner.lateral import LateralPlan
from planner.scene import LANE_COUNT, Scene, SceneCar, lane_centre_m, lane_of

# A car whose |lateral speed| is above this is taken to be changing lanes (traffic moves
# sideways at about 1.6 m/s; a car following a lane drifts far slower).
CHANGING_LANES_MPS = 0.4

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class EgoPrediction:
    """Ego trajectory relative to now: along-track offset and d at each time."""

    times_s: FloatArray
    ds_m: FloatArray  # s(t) - s(0)
    d_m: FloatArray


@dataclass(frozen=True, slots=True)
class SafetyVerdict:
    safe: bool
    min_distance_m: float  # smallest predicted distance to any checked car (inf if none)
    car_id: int | None  # the car that came closest
    at_time_s: float | None
    reason: str  # empty when safe


def predict_ego(
    plan: LateralPlan, s_now_m: float, times_s: FloatArray, ds_m: FloatArray
) -> EgoPrediction:
    """The ego along `plan` from unwrapped s_now, having driven ds_m[k] by times_s[k]
    (`along_plan` is the compiled form the check's predictions use)."""
    s = s_now_m + ds_m
    d = plan.d(np.maximum(s, plan.s0_m))
    return EgoPrediction(
        np.asarray(times_s, dtype=np.float64), np.asarray(ds_m, dtype=np.float64), d
    )


def plan_params(plan: LateralPlan) -> FloatArray:
    """What the kernels need of a lateral plan: s0, s1, d_end, then its six coefficients."""
    return np.array((plan.s0_m, plan.s1_m, plan.d_end_m, *plan.coef), dtype=np.float64)


# Plain functions that kernels compile in (register_jitable: no dispatcher of their own, so
# nothing to warm up, and the interpreter runs them as they read).
@register_jitable
def plan_d_at(params: FloatArray, s_m: float) -> float:
    """`LateralPlan.d` (planner/lateral.py) at one s, params from `plan_params`: the same
    operations (numpy's maximum and minimum, NaN included), so the same bits; past s1 the
    polynomial at u = 1, which `d` returns there too. Change the two together
    (tests/planner/test_compiled_assessment.py holds them to the same bits)."""
    s0 = params[0]
    s1 = params[1]
    if s1 <= s0:
        return params[2]
    u = (s_m - s0) / (s1 - s0)
    if not (u >= 0.0 or math.isnan(u)):
        u = 0.0
    if not (u <= 1.0 or math.isnan(u)):
        u = 1.0
    c0, c1, c2, c3, c4, c5 = params[3], params[4], params[5], params[6], params[7], params[8]
    return c0 + u * (c1 + u * (c2 + u * (c3 + u * (c4 + u * c5))))


@register_jitable
def ego_d_at(s_now_m: float, ds_m: float, params: FloatArray) -> float:
    """predict_ego's d after driving ds_m from s_now_m: the plan at max(s, s0)."""
    s = s_now_m + ds_m
    s0 = params[0]
    if not (s >= s0 or math.isnan(s)):  # np.maximum(s, s0)
        s = s0
    return plan_d_at(params, s)


@numba.njit(cache=True)
def along_plan(
    v0_mps: float, s_now_m: float, v_mps: FloatArray, dist_m: FloatArray, params: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A speed profile (planner/speed.py, from speed v0) as a prediction along the plan of
    `params`: distances and speeds from the start (0 and v0 first) and the ego's d there,
    as `predict_ego` gives it (the same bits)."""
    n = dist_m.shape[0]
    if v_mps.shape[0] != n:
        raise ValueError("a speed profile's speeds and distances differ in length")
    ds = np.empty(n + 1)
    speeds = np.empty(n + 1)
    d = np.empty(n + 1)
    ds[0] = 0.0
    speeds[0] = v0_mps
    for k in range(n):
        ds[k + 1] = dist_m[k]
        speeds[k + 1] = v_mps[k]
    for k in range(n + 1):
        d[k] = ego_d_at(s_now_m, ds[k], params)
    return ds, speeds, d


def lateral_destination_m(d_m: float, lateral_speed_mps: float) -> float:
    """Where a car ends up laterally: the next lane centre in the direction it moves, if it is
    changing lanes; its own d otherwise."""
    if abs(lateral_speed_mps) < CHANGING_LANES_MPS:
        return d_m
    lane = lane_of(d_m)
    centre = lane_centre_m(lane)
    if lateral_speed_mps > 0.0 and d_m >= centre - 0.2:
        lane += 1
    elif lateral_speed_mps < 0.0 and d_m <= centre + 0.2:
        lane -= 1
    return lane_centre_m(min(LANE_COUNT - 1, max(0, lane)))


def cars_to_check(
    scene: Scene,
    target_lane: int,
    corridor_m: float,
    lateral_speeds: Mapping[int, float] | None = None,
) -> list[SceneCar]:
    """Cars in the target lane, straddling into it (|d - centre| < corridor), or (lateral speeds
    known) changing lanes into it."""
    centre = lane_centre_m(target_lane)
    vd = lateral_speeds or {}
    out = []
    for c in scene.cars:
        if c.lane == target_lane or abs(c.d_m - centre) < corridor_m:
            out.append(c)
            continue
        # A car not changing lanes has its own d as destination: judged just above.
        rate = vd.get(c.id, 0.0)
        if (
            not abs(rate) < CHANGING_LANES_MPS
            and abs(lateral_destination_m(c.d_m, rate) - centre) < corridor_m
        ):
            out.append(c)
    return out


def predicted_distances(
    ego: EgoPrediction, cars: list[SceneCar], lateral_speeds: dict[int, float] | None = None
) -> FloatArray:
    """Distance matrix (cars x times): constant speed along the road; laterally, keeping d, or
    moving at its lateral speed to its destination lane centre (see lateral_destination_m)."""
    if not cars:
        return np.zeros((0, len(ego.times_s)))
    vd = lateral_speeds or {}
    gap0 = np.array([c.gap_m for c in cars])[:, None]
    v = np.array([c.speed_mps for c in cars])[:, None]
    d0 = np.array([c.d_m for c in cars])[:, None]
    rate = np.array([vd.get(c.id, 0.0) for c in cars])[:, None]
    dest = np.array([lateral_destination_m(c.d_m, vd.get(c.id, 0.0)) for c in cars])[:, None]
    moved = d0 + rate * ego.times_s[None, :]
    d = np.clip(moved, np.minimum(d0, dest), np.maximum(d0, dest))
    along = gap0 + v * ego.times_s[None, :] - ego.ds_m[None, :]
    across = d - ego.d_m[None, :]
    result: FloatArray = np.hypot(along, across)
    return result


def check_lane_change(
    ego: EgoPrediction,
    cars: list[SceneCar],
    threshold_m: float,
    lateral_speeds: dict[int, float] | None = None,
) -> SafetyVerdict:
    """Safe only if every predicted distance stays at or above the threshold."""
    dist = predicted_distances(ego, cars, lateral_speeds)
    if dist.size == 0:
        return SafetyVerdict(True, float("inf"), None, None, "")
    k, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
    closest = float(dist[k, j])
    car = cars[int(k)]
    t = float(ego.times_s[j])
    if closest < threshold_m:
        reason = (
            f"car {car.id} predicted {closest:.1f} m away at t+{t:.2f} s "
            f"(threshold {threshold_m:.1f} m)"
        )
        return SafetyVerdict(False, closest, car.id, t, reason)
    return SafetyVerdict(True, closest, car.id, t, "")
