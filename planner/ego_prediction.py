"""The ego's predicted trajectories for the safety check, driven as the controller would drive
them: the speed profile behind the leaders it follows (planner/following.py), under the same
curvature and speed limits as the path, every PREDICTION_STEP_S.

- `predict_scenarios`: along a plan, as the cars ahead go now and as they brake (to
  LEADER_BRAKE_FACTOR of their speed); judged by planner/manoeuvre.py.
- `no_room_to_stop`: the start rule for a car ahead in the target lane that may brake fully
  (planner/stop_room.py).

Pure functions; planner/lane_controller.py gathers the leaders and limits.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from planner.config import PlannerConfig
from planner.lateral import LateralPlan
from planner.safety import EgoPrediction, cars_to_check, predict_ego
from planner.scene import Scene
from planner.sent_path import PointState
from planner.speed import speed_profile
from planner.stop_room import (
    STOP_REACTION_S,
    brake_trigger,
    braked_speed_mps,
    equivalent_leader,
    stop_margin_m,
)

FloatArray = NDArray[np.float64]
PREDICTION_STEP_S = 0.1  # the check's time step (the path's is 0.02 s)
LEADER_BRAKE_FACTOR = 0.8  # the "leaders brake" scenario: cars ahead at this share of speed
Scenario = tuple[str, EgoPrediction, FloatArray]  # (name, trajectory, speeds)


def predict_scenarios(
    plan: LateralPlan,
    car: PointState,
    leaders: Sequence[tuple[float, float]],
    kappa: float,
    v_cap: float,
    close_follower: bool,
    config: PlannerConfig,
) -> list[Scenario]:
    """The ego along `plan` from `car`, behind `leaders` as they go now and as they brake.
    `kappa`, `v_cap`: the path's limits (planner/following.py `path_limits`): a prediction
    that brakes harder than the controller may while the plan uses the acceleration budget
    sideways is not a prediction (random lap 4000010 collided mid-change at 3 m/s^2)."""
    n = max(1, round(config.safety_horizon_s / PREDICTION_STEP_S))
    times = np.arange(n + 1, dtype=np.float64) * PREDICTION_STEP_S
    out = []
    braking = [(gap, v * LEADER_BRAKE_FACTOR) for gap, v in leaders]
    for name, ahead in (("nominal", leaders), ("leaders brake", braking)):
        v, _, dist = speed_profile(
            car.v, car.a, n, ahead, v_cap, config, kappa, close_follower, step_s=PREDICTION_STEP_S
        )
        ds = np.concatenate([[0.0], dist])
        speeds = np.concatenate([[car.v], v])
        out.append((name, predict_ego(plan, car.s, times, ds), speeds))
        if not leaders:
            break  # nobody ahead to brake
    return out


def no_room_to_stop(
    plan: LateralPlan,
    target: int,
    scene: Scene,
    car: PointState,
    leaders: Sequence[tuple[float, float]],
    kappa: float,
    v_cap: float,
    close_follower: bool,
    braking_ids: Collection[int],
    lateral_speeds: Mapping[int, float],
    config: PlannerConfig,
) -> str:
    """Why the ego, driving `plan`, could not stop behind a car ahead in `target` lane that
    may brake fully during the change (planner/stop_room.py); '' when it could for all.
    The ego drives on for STOP_REACTION_S, then follows the braking car as the controller
    would (its equivalent leader), with the braking the path allows beside the plan.
    Sweep laps adversarial 7000062 and 7000098 changed lanes behind such a car, which then
    braked at 11 m/s^2 mid-change."""
    cfg = config
    v_start = max(car.v, cfg.lane_change_min_speed_mps)
    horizon_s = plan.length_m / v_start + cfg.lane_change_slack_s
    speeds = dict(lateral_speeds)
    ahead = [
        c for c in cars_to_check(scene, target, cfg.follow_corridor_m, speeds) if c.gap_m > 0.0
    ]
    if not ahead:
        return ""
    n = max(1, round(cfg.safety_horizon_s / PREDICTION_STEP_S))
    react = min(n, max(1, round(STOP_REACTION_S / PREDICTION_STEP_S)))
    times = np.arange(n + 1, dtype=np.float64) * PREDICTION_STEP_S
    v1, a1, d1 = speed_profile(
        car.v, car.a, react, leaders, v_cap, cfg, kappa, close_follower, step_s=PREDICTION_STEP_S
    )
    moved = float(d1[-1])
    t_react = react * PREDICTION_STEP_S
    later = [(gap + v_l * t_react - moved, v_l) for gap, v_l in leaders]
    for c in ahead:
        trigger = brake_trigger(c, scene.cars, speeds, horizon_s)
        if trigger is None:
            continue
        floor = braked_speed_mps(trigger, trigger.id in braking_ids)
        gap_eq, v_eq = equivalent_leader(c.gap_m + c.speed_mps * t_react, c.speed_mps, floor)
        _, _, d2 = speed_profile(
            float(v1[-1]),
            float(a1[-1]),
            n - react,
            [*later, (gap_eq - moved, v_eq)],
            v_cap,
            cfg,
            kappa,
            close_follower,
            step_s=PREDICTION_STEP_S,
        )
        ds = np.concatenate(([0.0], d1, moved + d2))
        margin, at = stop_margin_m(c.gap_m, c.speed_mps, floor, times, ds, cfg.car_length_m)
        if margin < 0.0:
            return (
                f"car {c.id} {c.gap_m:.1f} m ahead in lane {target} may brake fully for car "
                f"{trigger.id}: no room to stop ({margin:.1f} m short at t+{at:.1f} s)"
            )
    return ""
