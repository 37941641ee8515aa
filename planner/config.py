"""PlannerConfig: every tunable of the low-level controller, in SI units named in the field.

Built once at the edge (CLI, env) and passed down; frozen so that a running controller never
changes behaviour under its own feet. Defaults are tuned to stay clear of the simulator's
monitors (PROTOCOL.md §7) with margin: the 7-digit rounding of the points we send alone costs
2-3 m/s² of measured acceleration, so the commanded accelerations are kept well below 10.
"""

from __future__ import annotations

from dataclasses import dataclass

MPH_TO_MPS = 0.44704


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    # Decisions
    decision_period_s: float = 1.0  # sim time between two policy calls (when settled)
    settle_tolerance_m: float = 0.3  # |d - lane centre| that counts as settled in a lane

    # Speed control (rule-based, an IDM-style follower)
    cruise_speed_mps: float = 49.6 * MPH_TO_MPS  # just under 50 MPH: 0.4435 m per 0.02 s
    speed_gain_per_s: float = 0.8  # free-road acceleration per m/s of speed error
    max_accel_mps2: float = 3.0
    comfort_decel_mps2: float = 3.0  # IDM's b
    max_decel_mps2: float = 8.0  # firm braking for cut-ins (lowered where the road curves)
    max_jerk_mps3: float = 3.0  # rate limit on the commanded acceleration
    # Rate limit when braking harder than comfort. The simulator's jerk is the change of
    # 1 s mean |a|, so a fast ramp to a bounded deceleration stays under its 10 m/s³.
    emergency_jerk_mps3: float = 25.0
    accel_budget_mps2: float = 9.0  # |a_T, a_N| the planner allows itself (monitor limit 10)
    accel_noise_mps2: float = 3.0  # a_N the 7-digit rounding of our points adds (PROTOCOL §10)
    time_gap_s: float = 0.6  # desired time headway to a leader
    min_gap_m: float = 3.0  # bumper-to-bumper standstill gap
    car_length_m: float = 5.0  # centre-to-centre distance that means touching (4.47 m + margin)
    follow_corridor_m: float = 3.0  # a car whose |d - ego lane| is below this is in our way
    lateral_accel_max_mps2: float = 4.5  # speed cap in curves (road curvature at lane offset)

    # Trajectory
    horizon_points: int = 50  # points sent per control (1 s)
    keep_points: int = 6  # unconsumed points re-sent unchanged (0.12 s of latency cover)
    # Keeping a lane, a frame may re-plan only once this many points were driven since the
    # last plan (or at once after a reset); before that it answers the points left, unchanged,
    # without looking at the scene (a change under way always plans every frame). 3 makes a
    # 1-tick lap plan like a 3-tick one, for a third of the planner's work (README, Speed,
    # rounds seven and fifteen). Off from round seven to fourteen: its sweep incidents were
    # traced to two planner faults that met other laps (moving off, turning into a way
    # astride), both fixed, and its paired sweeps since show none of its own. 1: every frame.
    replan_points: int = 3
    lane_change_min_s: float = 2.4  # duration of a lane change on a straight
    lane_change_max_s: float = 5.0
    lane_change_lateral_budget_mps2: float = 5.0  # road + lane-change lateral acceleration
    lane_change_min_speed_mps: float = 8.0  # slower than this, a change is not started
    recentre_distance_m: float = 30.0  # smooth return to the lane centre after a reset

    # Safety check (the paper's rule-based constraint)
    safety_distance_m: float = 10.0  # predicted ego-car distance below this vetoes a change
    safety_horizon_s: float = 5.0  # how far ahead the check predicts
    # Re-checked every frame of a change until the ego crosses the lane line: a predicted
    # distance below this (smaller than the start threshold: hysteresis) aborts the change.
    abort_distance_m: float = 6.0
    # A change that braking has slowed is shortened (in s) to end by its planned time plus this.
    lane_change_slack_s: float = 0.5
    lateral_speed_window_s: float = 0.2  # other cars' lateral speed: d difference over this

    # Scene
    scene_range_m: float = 200.0  # cars farther along the road than this are dropped
