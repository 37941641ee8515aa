"""The ego's predicted trajectories for the safety check, driven as the controller would drive
them: the speed profile behind the leaders it follows (planner/following.py), under the same
curvature and speed limits as the path, every PREDICTION_STEP_S.

- `predict_scenarios`: along a plan, as the cars ahead go now and as they brake (to
  LEADER_BRAKE_FACTOR of their speed); judged by planner/manoeuvre.py.
- `stop_risk`: a car ahead in the target lane (or the lane being left) that may brake fully
  with no room to stop behind it (planner/stop_room.py), folded into every move's
  assessment by `with_stop_risk`.

Pure functions; planner/lane_controller.py gathers the leaders and limits.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.config import PlannerConfig
from planner.lateral import LateralPlan
from planner.manoeuvre import LATERAL_CONFLICT_M, Assessment
from planner.safety import (
    EgoPrediction,
    along_plan,
    cars_to_check,
    lateral_destination_m,
    plan_params,
)
from planner.scene import Scene, SceneCar
from planner.sent_path import PointState
from planner.speed import speed_profile
from planner.stop_room import (
    STOP_MARGIN_M,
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
    params = plan_params(plan)
    for name, ahead in (("nominal", leaders), ("leaders brake", braking)):
        v, _, dist = speed_profile(
            car.v, car.a, n, ahead, v_cap, config, kappa, close_follower, step_s=PREDICTION_STEP_S
        )
        ds, speeds, d = along_plan(float(car.v), float(car.s), v, dist, params)
        out.append((name, EgoPrediction(times, ds, d), speeds))
        if not leaders:
            break  # nobody ahead to brake
    return out


@dataclass(frozen=True, slots=True)
class StopRisk:
    """A car ahead that may brake fully with no room for the ego to stop behind it."""

    car_id: int
    trigger_id: int  # the car it would brake for
    margin_m: float  # negative: how far short
    at_time_s: float
    distance_m: float  # the predicted centre gap then
    required_m: float  # a car length and STOP_MARGIN_M
    first_conflict_s: float

    def scenario(self) -> str:
        return f"no room to stop if it brakes fully for car {self.trigger_id}"


def stop_risk(
    plan: LateralPlan,
    lanes: Sequence[int],
    scene: Scene,
    car: PointState,
    leaders: Sequence[tuple[float, float]],
    kappa: float,
    v_cap: float,
    close_follower: bool,
    braking_ids: Collection[int],
    lateral_speeds: Mapping[int, float],
    config: PlannerConfig,
    checked: Sequence[SceneCar] | None = None,
) -> StopRisk | None:
    """The worst car ahead in `lanes` (the target lane, and mid-move the lane being left)
    that may brake fully during the move with no room for the ego, driving `plan`, to stop
    behind it while the two overlap laterally (planner/stop_room.py); None when there is room
    behind every one. The ego drives on for STOP_REACTION_S, then follows the braking car as
    the controller would (its equivalent leader), with the braking the path allows beside
    the plan. Sweep laps adversarial 7000062 and 7000098 changed lanes behind such a car,
    which then braked at 11 m/s^2 mid-change; adversarial 9000007 turned back into its lane
    behind one, random 9000030 turned back while still behind one in the lane it left.
    `checked`: the cars of `lanes` by `cars_to_check` under `lateral_speeds`, lane by lane
    without repeats, when the caller has them (the safety check's own list)."""
    cfg = config
    v_start = max(car.v, cfg.lane_change_min_speed_mps)
    horizon_s = max(0.0, plan.s1_m - car.s) / v_start + cfg.lane_change_slack_s
    ahead: dict[int, SceneCar] = {}
    if checked is None:
        for lane in lanes:
            for c in cars_to_check(scene, lane, cfg.follow_corridor_m, lateral_speeds):
                if c.gap_m > 0.0:
                    ahead[c.id] = c
    else:
        ahead = {c.id: c for c in checked if c.gap_m > 0.0}
    # The cars ahead that may brake fully, and what for; the ego's braking profile only when
    # one may (most moves have none).
    triggers = []
    for c in ahead.values():
        trigger = brake_trigger(c, scene.cars, lateral_speeds, horizon_s)
        if trigger is not None:
            triggers.append((c, trigger))
    if not triggers:
        return None
    n = max(1, round(cfg.safety_horizon_s / PREDICTION_STEP_S))
    react = min(n, max(1, round(STOP_REACTION_S / PREDICTION_STEP_S)))
    times = np.arange(n + 1, dtype=np.float64) * PREDICTION_STEP_S
    v1, a1, d1 = speed_profile(
        car.v, car.a, react, leaders, v_cap, cfg, kappa, close_follower, step_s=PREDICTION_STEP_S
    )
    moved = float(d1[-1])
    t_react = react * PREDICTION_STEP_S
    later = [(gap + v_l * t_react - moved, v_l) for gap, v_l in leaders]
    worst: StopRisk | None = None
    for c, trigger in triggers:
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
        # Side by side when the two d are under LATERAL_CONFLICT_M apart: the ego's along the
        # plan (in s, so braking keeps it on the same line), the car's moving to its lane.
        ego_d = plan.d(np.maximum(car.s + ds, plan.s0_m))
        rate = lateral_speeds.get(c.id, 0.0)
        dest = lateral_destination_m(c.d_m, rate)
        car_d = np.clip(c.d_m + rate * times, min(c.d_m, dest), max(c.d_m, dest))
        side_by_side = np.abs(car_d - ego_d) < LATERAL_CONFLICT_M
        margin, at, first = stop_margin_m(
            c.gap_m, c.speed_mps, floor, times, ds, cfg.car_length_m, side_by_side
        )
        if margin < 0.0 and (worst is None or margin < worst.margin_m):
            required = cfg.car_length_m + STOP_MARGIN_M
            worst = StopRisk(c.id, trigger.id, margin, at, margin + required, required, first)
    return worst


def with_stop_risk(assessment: Assessment, risk: StopRisk | None) -> Assessment:
    """The assessment with a stop risk folded in: its margin, car and moment where it is the
    worse, and the earlier first conflict."""
    if risk is None:
        return assessment
    first = min(assessment.first_conflict_s, risk.first_conflict_s)
    if risk.margin_m >= assessment.margin_m:
        return dataclasses.replace(assessment, first_conflict_s=first)
    return dataclasses.replace(
        assessment,
        margin_m=risk.margin_m,
        car_id=risk.car_id,
        at_time_s=risk.at_time_s,
        distance_m=risk.distance_m,
        required_m=risk.required_m,
        scenario=risk.scenario(),
        first_conflict_s=first,
    )
