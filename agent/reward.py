"""The paper's reward (Eq. 7), computed only from what telemetry shows.

    r = -10                      a collision happens during the decision period
        -5                       illegal change (left from the left lane, right from the right)
        -3                       invalid change (a change asked with no car ahead in the lane)
        0.04 (v - 25) - 0.3      legal change (the change was started, no collision)
        0.04 (v - 25)            normal drive

v is the ego's mean speed in MPH over the decision period (the telemetry frames since the last
decision). The cases are tried in that order, so a collision outweighs everything.
Interpretation where the paper is silent, documented here once:
- "no car in front" means no car ahead in the ego's lane within the grid's 60 m horizon, judged
  on the scene the decision was made on;
- a change the safety check vetoed did not happen: it scores as normal drive, unless it was
  invalid (asked with no car ahead), which is the agent's choice and is penalised regardless;
- a collision is any frame of the period in which the ego's box overlaps another car's box
  (both 4.47 m x 2.43 m, oriented, centred 0.157 m behind the reported position; other cars'
  headings from their velocity), so it needs no ground truth from the simulator.

Pure functions and one small accumulator; nothing here knows about mock_sim, so the same code
scores experience from the real simulator (`serve --train`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.actions import Action
from planner.messages import Telemetry
from planner.scene import Scene

CAR_LENGTH_M = 4.47
CAR_WIDTH_M = 2.43
BOX_OFFSET_M = 0.157  # box centre behind the reported position, along the heading
MIN_HEADING_SPEED_MPS = 0.1  # below this a car's velocity gives no heading; use the ego's
CAR_AHEAD_HORIZON_M = 60.0


@dataclass(frozen=True, slots=True)
class RewardConfig:
    """The paper's constants (Sec. III-B.3)."""

    collision: float = -10.0
    illegal_change: float = -5.0
    invalid_change: float = -3.0
    lane_change: float = -0.3
    speed_gain: float = 0.04  # lambda
    reference_speed_mph: float = 25.0


PAPER_REWARD = RewardConfig()


@dataclass(frozen=True, slots=True)
class DecisionOutcome:
    """What happened between one decision and the next."""

    asked: Action
    illegal: bool  # the asked change had no lane to go to
    changed: bool  # a lane change was started (legal and not vetoed)
    car_ahead: bool  # a car ahead in the ego's lane, at decision time
    collision: bool
    mean_speed_mph: float


def speed_reward(mean_speed_mph: float, config: RewardConfig = PAPER_REWARD) -> float:
    return config.speed_gain * (mean_speed_mph - config.reference_speed_mph)


def reward(outcome: DecisionOutcome, config: RewardConfig = PAPER_REWARD) -> float:
    """Eq. 7 of the paper, cases in the paper's order."""
    if outcome.collision:
        return config.collision
    if outcome.asked != Action.KEEP and outcome.illegal:
        return config.illegal_change
    if outcome.asked != Action.KEEP and not outcome.car_ahead:
        return config.invalid_change
    base = speed_reward(outcome.mean_speed_mph, config)
    return base + config.lane_change if outcome.changed else base


def car_ahead(scene: Scene, horizon_m: float = CAR_AHEAD_HORIZON_M) -> bool:
    """Is there a car ahead of the ego in its own lane within `horizon_m`?"""
    leader = scene.leader(scene.ego_lane)
    return leader is not None and leader.gap_m <= horizon_m


def _box_centres(x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    return np.stack([x - BOX_OFFSET_M * np.cos(yaw), y - BOX_OFFSET_M * np.sin(yaw)], axis=-1)


# Centres (reported positions) farther apart than this cannot pass the `near` test of
# `overlapping_cars`: box centres are at most 2 x BOX_OFFSET_M nearer than the reported ones.
_FAR_APART_M = math.hypot(CAR_LENGTH_M, CAR_WIDTH_M) + 2.0 * BOX_OFFSET_M + 0.01


def overlapping_cars(telemetry: Telemetry) -> list[int]:
    """Ids of sensor_fusion cars whose box overlaps the ego's (separating-axis test)."""
    if not telemetry.sensor_fusion:
        return []
    # Every frame is scored and nearly all have no car within a car length: a plain-float
    # test of the reported positions answers those without the numpy work below.
    x, y = telemetry.x_m, telemetry.y_m
    far_sq = _FAR_APART_M * _FAR_APART_M
    if all((r[1] - x) ** 2 + (r[2] - y) ** 2 > far_sq for r in telemetry.sensor_fusion):
        return []
    return _overlapping_cars_sat(telemetry)


def _overlapping_cars_sat(telemetry: Telemetry) -> list[int]:
    """`overlapping_cars` without the far-apart shortcut: the separating-axis test of every
    car near enough (the reference the shortcut is tested against)."""
    if not telemetry.sensor_fusion:
        return []
    rows = np.asarray(telemetry.sensor_fusion, dtype=np.float64)
    ego_yaw = math.radians(telemetry.yaw_deg)
    speed = np.hypot(rows[:, 3], rows[:, 4])
    yaw = np.where(speed >= MIN_HEADING_SPEED_MPS, np.arctan2(rows[:, 4], rows[:, 3]), ego_yaw)
    ego = _box_centres(np.array([telemetry.x_m]), np.array([telemetry.y_m]), np.array([ego_yaw]))[0]
    others = _box_centres(rows[:, 1], rows[:, 2], yaw)
    delta = others - ego
    near = np.hypot(delta[:, 0], delta[:, 1]) <= math.hypot(CAR_LENGTH_M, CAR_WIDTH_M)
    half_l, half_w = CAR_LENGTH_M / 2.0, CAR_WIDTH_M / 2.0
    ego_axes = np.array(
        [[math.cos(ego_yaw), math.sin(ego_yaw)], [-math.sin(ego_yaw), math.cos(ego_yaw)]]
    )
    hits: list[int] = []
    for i in np.flatnonzero(near):
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        axes = np.vstack([ego_axes, [[c, s], [-s, c]]])
        separated = False
        for axis in axes:
            extent_ego = half_l * abs(ego_axes[0] @ axis) + half_w * abs(ego_axes[1] @ axis)
            extent_car = half_l * abs(axes[2] @ axis) + half_w * abs(axes[3] @ axis)
            if abs(delta[i] @ axis) > extent_ego + extent_car:
                separated = True
                break
        if not separated:
            hits.append(int(rows[i, 0]))
    return hits


def collides(telemetry: Telemetry) -> bool:
    """Does the ego's box overlap any reported car's box in this frame?"""
    return bool(overlapping_cars(telemetry))


class DecisionPeriod:
    """Accumulates the telemetry frames of one decision period: mean speed and collisions."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._speed_sum_mph = 0.0
        self._frames = 0
        self.collision = False

    def add(self, telemetry: Telemetry) -> None:
        self._speed_sum_mph += telemetry.speed_mph
        self._frames += 1
        if not self.collision and collides(telemetry):
            self.collision = True

    @property
    def frames(self) -> int:
        return self._frames

    @property
    def mean_speed_mph(self) -> float:
        return self._speed_sum_mph / self._frames if self._frames else 0.0
