"""What the speed controller follows, and the limits it drives under: the cars ahead in our
way (with the rest point of a car braking hard, and cut-ins from the next lane), whether a close
follower limits our braking, and the curvature and speed cap of a lateral plan.

Pure functions of the scene and what the controller remembers of the traffic
(planner/traffic_history.py); planner/lane_controller.py calls them for its path and its
predictions alike, so that the check predicts the path the controller will drive.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping

from planner.config import PlannerConfig
from planner.lateral import LateralPlan
from planner.map_tables import MapTables
from planner.safety import lateral_destination_m
from planner.scene import Scene
from planner.sent_path import PointState
from planner.stop_room import HARDEST_BRAKE_MPS2

CUT_IN_MIN_LATERAL_MPS = 0.4  # a car in the next lane moving sideways faster than this
CUT_IN_LOOKAHEAD_S = 2.0  # and heading into our corridor within this time is followed
CLOSE_FOLLOWER_M = 25.0  # a car this close behind, in our way, limits our braking
BRAKING_LEADER_M = 60.0  # a braking car this close ahead lifts that limit


def cutting_in(lateral_speed_mps: float, d_m: float, ego_d_m: float, config: PlannerConfig) -> bool:
    """A car moving sideways toward our corridor (a cut-in from the next lane): follow it
    from the moment its lateral speed shows, not once it is already in our way (a car
    merging a few metres ahead is too close to stop for by then)."""
    vd = lateral_speed_mps
    if abs(vd) < CUT_IN_MIN_LATERAL_MPS:
        return False
    # No further than the lane it is moving to: a car crossing from lane 0 to lane 1 is no
    # cut-in for a car in lane 2 (a dense lap stopped dead for one, and the restart from rest
    # flagged max_accel: rule-based 1006003).
    dest = lateral_destination_m(d_m, vd)
    d_pred = min(max(d_m + vd * CUT_IN_LOOKAHEAD_S, min(d_m, dest)), max(d_m, dest))
    return abs(d_pred - ego_d_m) < config.follow_corridor_m


def leaders_ahead(
    scene: Scene,
    car: PointState,
    lane_centres_m: Collection[float],
    braking_ids: Collection[int],
    lateral_speeds: Mapping[int, float],
    config: PlannerConfig,
    anchor_s: float,
    t_anchor_s: float,
) -> list[tuple[float, float]]:
    """(gap from the anchor, speed) of the cars ahead in our corridor (near the ego's d or a
    lane centre in `lane_centres_m`, or cutting in), nearest first."""
    ahead = car.s - anchor_s  # <= 0: the anchor is ahead of the car
    corridor = config.follow_corridor_m
    out = []
    centres = tuple(lane_centres_m)
    ego_d = car.d
    for c in scene.cars:
        if c.gap_m <= 0.0:
            continue
        d = c.d_m
        if abs(d - ego_d) >= corridor:  # not near us: near a lane centre, or cutting in?
            for x in centres:
                if abs(d - x) < corridor:
                    break
            else:
                vd = lateral_speeds.get(c.id, 0.0)
                # cutting_in's own first test, inlined: most cars are not moving sideways.
                if abs(vd) < CUT_IN_MIN_LATERAL_MPS or not cutting_in(vd, d, ego_d, config):
                    continue
        gap = c.gap_m + c.speed_mps * t_anchor_s + ahead
        out.append((gap, c.speed_mps))
        if c.id in braking_ids:
            # A car braking hard may not stop braking (PROTOCOL.md §8: a follower brakes at
            # full brake toward 45 % of its leader's speed, and a stopped leader stops it). Its
            # rest point is followed too, as a car standing there: a lap collided mid-change
            # following such a car at its current speed (random 4000010).
            v = c.speed_mps
            out.append((gap + v * v / (2.0 * HARDEST_BRAKE_MPS2), 0.0))
    out.sort()
    # A car at rest at a gap is stricter than any car farther on, so three are enough.
    return out[:3]


def close_follower(
    scene: Scene | None, ego_d_m: float, braking_ids: Collection[int], config: PlannerConfig
) -> bool:
    """A car close behind, laterally in our way (it would hit us if we braked hard), and no
    car ahead in our way braking hard: the limit on our braking assumes leaders hold their
    speed, and a leader braking at a simulator car's 10 m/s^2 (PROTOCOL.md §8's unit bug)
    must be answered at once (a dense lap hit one with the limit on)."""
    if scene is None:
        return False
    limit = config.follow_corridor_m
    follower = False
    for c in scene.cars:  # one pass: a braking leader anywhere in the list decides
        gap = c.gap_m
        if gap > 0.0:
            if gap < BRAKING_LEADER_M and c.id in braking_ids and abs(c.d_m - ego_d_m) < limit:
                return False
        elif -CLOSE_FOLLOWER_M < gap < 0.0 and abs(c.d_m - ego_d_m) < limit:
            follower = True
    return follower


def path_limits(
    tables: MapTables, plan: LateralPlan, at: PointState, config: PlannerConfig
) -> tuple[float, float]:
    """(worst curvature ahead, speed cap) for driving `plan` from `at`: the road's over the
    next second plus the plan's peak while it is under way."""
    v_cap = tables.speed_cap_mps(at.s, config.cruise_speed_mps)
    kappa = tables.curvature_ahead(at.s, at.v)
    peak = plan.peak_curvature_per_m
    if not plan.done_at(at.s):
        kappa += peak
        # The plan is in s: its lateral acceleration grows with v^2. A change sized for a low
        # speed (a way back at 2 m/s) must not be driven faster than its budget allows while
        # the car speeds up (hypothesis: 11.4 m/s^2 on a way back at 7 m/s).
        if peak > 0.0:
            lateral_room = config.accel_budget_mps2 - config.accel_noise_mps2
            v_cap = min(v_cap, math.sqrt(lateral_room / peak))
    return kappa, v_cap
