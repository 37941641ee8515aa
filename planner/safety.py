"""The paper's rule-based constraint: veto a lane change whose predicted trajectory comes too close.

The ego's predicted trajectory is the planned one: the lateral plan the change would follow,
driven with the speed the longitudinal controller would plan (following the cars ahead in both
lanes); every car near the target lane is predicted at constant speed, keeping its d.
If at any sampled moment over the horizon the distance between the two (in the road frame:
along-track and lateral) is below the threshold, the change is unsafe. Pure functions: the
controller decides what to do with the verdict (cancel and keep the lane, count, log).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.lateral import LateralPlan
from planner.scene import Scene, SceneCar, lane_centre_m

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
    """The ego along `plan` from unwrapped s_now, having driven ds_m[k] by times_s[k]."""
    s = s_now_m + ds_m
    d = plan.d(np.maximum(s, plan.s0_m))
    return EgoPrediction(
        np.asarray(times_s, dtype=np.float64), np.asarray(ds_m, dtype=np.float64), d
    )


def cars_to_check(scene: Scene, target_lane: int, corridor_m: float) -> list[SceneCar]:
    """Cars in the target lane, or straddling into it (|d - centre| < corridor)."""
    centre = lane_centre_m(target_lane)
    return [c for c in scene.cars if c.lane == target_lane or abs(c.d_m - centre) < corridor_m]


def predicted_distances(ego: EgoPrediction, cars: list[SceneCar]) -> FloatArray:
    """Distance matrix (cars x times) under the constant-speed, keep-lane prediction."""
    if not cars:
        return np.zeros((0, len(ego.times_s)))
    gap0 = np.array([c.gap_m for c in cars])[:, None]
    v = np.array([c.speed_mps for c in cars])[:, None]
    d = np.array([c.d_m for c in cars])[:, None]
    along = gap0 + v * ego.times_s[None, :] - ego.ds_m[None, :]
    across = d - ego.d_m[None, :]
    result: FloatArray = np.hypot(along, across)
    return result


def check_lane_change(
    ego: EgoPrediction, cars: list[SceneCar], threshold_m: float
) -> SafetyVerdict:
    """Safe only if every predicted distance stays at or above the threshold."""
    dist = predicted_distances(ego, cars)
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
