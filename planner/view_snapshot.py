"""Snapshots the controller publishes for a live view (see planner.observer): pure builders.

Only called while somebody watches. Positions are map (x, y) in metres, rounded to 1 cm, so a
viewer can draw them without knowing the planner's Frenet frame. Predictions are sampled every
0.1 s of the safety check's horizon.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from planner.safety import lateral_destination_m

if TYPE_CHECKING:
    from planner.lane_controller import Decision
    from planner.safety import EgoPrediction, SafetyVerdict
    from planner.scene import SceneCar
    from planner.track import Track

PREDICTION_EVERY = 5  # samples of 0.02 s: one drawn point per 0.1 s


def _points(x: np.ndarray, y: np.ndarray) -> list[list[float]]:
    xy: list[list[float]] = np.round(np.stack([x, y], axis=1), 2).tolist()
    return xy


def decision_snapshot(decision: Decision) -> dict[str, Any]:
    """One policy decision and what the controller made of it."""
    return {
        "t_s": round(decision.sim_time_s, 2),
        "lane": decision.lane,
        "asked": decision.action_asked.name,
        "taken": decision.action_taken.name,
        "vetoed": decision.vetoed,
        "illegal": decision.illegal,
        "reason": decision.veto_reason,
        "target_lane": decision.target_lane,
    }


def safety_snapshot(
    track: Track,
    *,
    sim_time_s: float,
    ego_s_m: float,
    target_lane: int,
    threshold_m: float,
    ego: EgoPrediction,
    cars: list[SceneCar],
    lateral_speeds: dict[int, float],
    verdict: SafetyVerdict,
) -> dict[str, Any]:
    """The trajectories one safety check predicted (the ego's and each checked car's), drawn
    the way `planner.safety.predicted_distances` moves them, with the verdict."""
    pick = slice(None, None, PREDICTION_EVERY)
    times = ego.times_s[pick]
    n = len(times)
    s_all = [ego_s_m + ego.ds_m[pick]]
    d_all = [ego.d_m[pick]]
    for car in cars:
        rate = lateral_speeds.get(car.id, 0.0)
        dest = lateral_destination_m(car.d_m, rate)
        d_all.append(np.clip(car.d_m + rate * times, min(car.d_m, dest), max(car.d_m, dest)))
        s_all.append(ego_s_m + car.gap_m + car.speed_mps * times)
    x, y = track.to_xy(np.concatenate(s_all), np.concatenate(d_all))  # one call for all
    ego_pts = _points(x[:n], y[:n])
    predicted = [
        {
            "id": car.id,
            "points": _points(x[(k + 1) * n : (k + 2) * n], y[(k + 1) * n : (k + 2) * n]),
        }
        for k, car in enumerate(cars)
    ]
    return {
        "t_s": round(sim_time_s, 2),
        "target_lane": target_lane,
        "threshold_m": threshold_m,
        "safe": verdict.safe,
        "reason": verdict.reason,
        "min_distance_m": None
        if not np.isfinite(verdict.min_distance_m)
        else round(verdict.min_distance_m, 2),
        "closest_car": verdict.car_id,
        "at_time_s": verdict.at_time_s,
        "step_s": round(float(times[1] - times[0]), 3) if len(times) > 1 else 0.0,
        "ego": ego_pts,
        "cars": predicted,
    }
