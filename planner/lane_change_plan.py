"""The lateral plans of a lane change: a new change (or the way back), and a change kept on time.

Pure functions of the anchor (the last point kept from the previous path), the current plan
and the config; the controller (planner/lane_controller.py) decides when to ask and whether the
safety check lets the plan be taken. `less_dangerous` is its rule for picking a way out when a
move under way has become unsafe.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.config import PlannerConfig
from planner.lateral import LateralPlan
from planner.manoeuvre import Assessment
from planner.scene import lane_centre_m
from planner.sent_path import PointState
from planner.track import Track

LANE_CHANGE_PEAK_FACTOR = 10.0 / math.sqrt(3.0)  # quintic: peak d'' = 5.77 * width / T^2
MAX_LENGTHEN_S = 0.5  # the most a plan is lengthened for its lateral acceleration
SWITCH_GAIN_M = 1.0  # both ways out unsafe: switch only for this much more predicted margin
SWITCH_GAIN_STEPS = 10  # (or, both collision-safe, this many fewer steps astride)
DT_S = 0.02
FloatArray = NDArray[np.float64]
# Both ways out unsafe: the other way is taken (even after a turn) when the way we head for
# conflicts within IMMINENT_S and the other way only IMMINENT_GAIN_S later or more (random lap
# 7000063: a car cut into the lane a way back headed for, alongside; braking could not help).
IMMINENT_S = 1.0
IMMINENT_GAIN_S = 1.0
MAX_TURNS = 3  # turns of one change fleeing an imminent conflict (a safe way is always taken)


def lane_change_plan(
    track: Track,
    cfg: PlannerConfig,
    anchor: PointState,
    current: LateralPlan,
    target: int,
    min_duration_s: float | None = None,
) -> LateralPlan:
    """Quintic from the anchor to the target centre, long enough for the lateral budget."""
    # The plan is in s, so its lateral acceleration grows with v^2: size it for the fastest
    # the car may go during the change (it may be accelerating), not only today's speed.
    # A way back (min_duration_s given) is sized for today's speed: a long plan at low
    # speed would carry the car further across the line before it turns.
    floor_v = cfg.lane_change_min_speed_mps if min_duration_s is None else 3.0
    v = min(
        max(cfg.cruise_speed_mps, anchor.v),
        max(anchor.v, floor_v) + cfg.max_accel_mps2 * cfg.lane_change_min_s,
    )
    if min_duration_s is not None:
        v = min(v, max(anchor.v, floor_v) + 0.5 * cfg.max_accel_mps2 * min_duration_s)
    # Worst road curvature over the longest change, at this speed.
    s_probe = anchor.s + probe_grid(v * cfg.lane_change_max_s)
    a_road = float(np.abs(track.curvature(s_probe)).max()) * v * v * 1.1
    budget = max(cfg.lane_change_lateral_budget_mps2 - a_road, 0.8)
    # A way back may use the whole monitor budget less the rounding noise (not comfort).
    ceiling = budget
    if min_duration_s is not None:
        ceiling = max(cfg.accel_budget_mps2 - cfg.accel_noise_mps2 - a_road, budget)
    width = abs(lane_centre_m(target) - anchor.d)
    duration = math.sqrt(LANE_CHANGE_PEAK_FACTOR * width / budget)
    shortest = cfg.lane_change_min_s if min_duration_s is None else min_duration_s
    duration = min(cfg.lane_change_max_s, max(shortest, duration))
    d0, slope, curv = current.derivatives(anchor.s)
    plan = LateralPlan.between(
        anchor.s, d0, slope, curv, anchor.s + v * duration, lane_centre_m(target)
    )
    # The duration above ignores the lateral speed the car already has: turning back
    # mid-change needs more room. Lengthen until the plan's own peak fits the budget.
    # Not much longer, though: a long plan carries the car further the wrong way first.
    longest = min(cfg.lane_change_max_s, shortest + MAX_LENGTHEN_S)
    while plan.peak_curvature_per_m * v * v > ceiling and duration < longest:
        duration = min(longest, duration + 0.25)
        plan = LateralPlan.between(
            anchor.s, d0, slope, curv, anchor.s + v * duration, lane_centre_m(target)
        )
    return plan


PROBE_POINTS = 24  # road curvature samples over the longest change
_PROBE_STEPS = np.arange(PROBE_POINTS, dtype=np.float64)


def probe_grid(stop_m: float) -> FloatArray:
    """np.linspace(0.0, stop_m, PROBE_POINTS), the same bits without its general set-up
    (a third of a plan's cost): numpy's own steps for a start of 0."""
    div = PROBE_POINTS - 1
    step = stop_m / div
    if step == 0:
        grid = _PROBE_STEPS / div
        grid = grid * stop_m
    else:
        grid = _PROBE_STEPS * step
    grid += 0.0
    grid[-1] = stop_m
    return grid


def shortened_change(
    cfg: PlannerConfig,
    anchor: PointState,
    keep: int,
    plan: LateralPlan,
    change_end_s: float,
    sim_time_s: float,
) -> LateralPlan | None:
    """The remaining change re-planned to end on time, or None when it already does.

    Braking stretches a plan in s, and a car that lingers across the lane line at low speed
    trips the straddle monitor and is invisible to the traffic behind it. The new plan is
    never shorter than the lateral acceleration budget allows."""
    remaining_m = plan.s1_m - anchor.s
    if remaining_m <= 0.0:
        return None
    d0, slope, curv = plan.derivatives(anchor.s)
    width = abs(plan.d_end_m - d0)
    quickest = math.sqrt(LANE_CHANGE_PEAK_FACTOR * width / cfg.lane_change_lateral_budget_mps2)
    time_left = max(change_end_s - (sim_time_s + keep * DT_S), quickest, 0.3)
    v = max(anchor.v, 0.5)
    if remaining_m <= 1.2 * v * time_left:
        return None
    # Never shorter than the budget allows at the fastest the car may reach meanwhile.
    v_peak = min(max(cfg.cruise_speed_mps, v), v + cfg.max_accel_mps2 * time_left)
    length = min(remaining_m, max(v * time_left, v_peak * quickest, 1.0))
    return LateralPlan.between(anchor.s, d0, slope, curv, anchor.s + length, plan.d_end_m)


def less_dangerous(alt: Assessment, current: Assessment) -> bool:
    """Take the other way out when it is safe, or clearly less dangerous: first by the
    predicted collision margin, then (both collision-safe) by the time astride."""
    if alt.safe:
        return True
    if not current.collision_safe or not alt.collision_safe:
        return alt.margin_m > current.margin_m + SWITCH_GAIN_M
    return alt.straddle_steps < current.straddle_steps - SWITCH_GAIN_STEPS


def sooner_danger(alt: Assessment, current: Assessment) -> bool:
    """The way we head for conflicts within IMMINENT_S and the other way clearly later: a
    conflict seconds away (often a speculative follower at 60 MPH) leaves time to re-plan,
    one under a second away does not. Worst margins alone missed this (both about -6 m)."""
    if current.collision_safe:
        return False
    soon = current.first_conflict_s
    return soon <= IMMINENT_S and alt.first_conflict_s >= soon + IMMINENT_GAIN_S


def take_other_way(alt: Assessment, current: Assessment, turns: int, into_own_lane: bool) -> bool:
    """Whether a change under way turns round to the other way out (`alt`), after `turns`
    turns, `into_own_lane` when that way leads into the lane the car's centre is still in.

    The first turn may take the less dangerous way; after that only a safe one. Both ways
    unsafe, each turn made the other look better and the car swung between the lanes until
    the straddle monitor flagged it (real map, lap 1005014: 5 turns). Up to MAX_TURNS turns
    may also flee a conflict under a second away for one clearly later (`sooner_danger`):
    random lap 7000063 sat on a way back into a car cutting in alongside, both ways "unsafe"
    by their worst margins. Fleeing into the lane the car is still in crosses no line, so it
    cannot swing, and the count does not bound it: random lap 10000086, after 3 turns, went
    on from lane 0 into a car cutting into lane 1 alongside (0.8 s away) while lane 0's first
    conflict was 3 s away.

    A flight never turns into a way whose own prediction trips the straddle monitor from one
    that does not: a sure incident for a conflict that braking may still answer. Random lap
    14000040 fled a car 1 s away into a way predicted 165 steps astride (the car, still in
    the band, had to cross back first); Table II lap 1000003 into a way predicted to stop
    mid-move. Both stayed astride past the monitor's 3 s."""
    if alt.safe:
        return True
    if turns == 0 and less_dangerous(alt, current):
        return True
    return would_flee(alt, current, turns, into_own_lane) and not flight_trips_monitor(alt, current)


def would_flee(alt: Assessment, current: Assessment, turns: int, into_own_lane: bool) -> bool:
    """A flight from an imminent conflict that the turn count allows (`take_other_way`)."""
    return (turns < MAX_TURNS or into_own_lane) and sooner_danger(alt, current)


def flight_trips_monitor(alt: Assessment, current: Assessment) -> bool:
    """Turning to `alt` would trade a way that keeps within the straddle monitor for one
    predicted to trip it."""
    return alt.trips_straddle_monitor and not current.trips_straddle_monitor
