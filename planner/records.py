"""What the controller reports about itself: one record per policy decision, and counters.

Plain value objects, read by the agent (decision steps, online learning), the bridge's ops log
and the live view; the controller (planner/lane_controller.py) is their only writer.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.actions import Action


@dataclass(frozen=True, slots=True)
class Decision:
    """What happened to one policy decision."""

    sim_time_s: float
    lane: int  # the lane the ego was settled in
    action_asked: Action
    action_taken: Action
    illegal: bool  # LEFT from lane 0 or RIGHT from the last lane: the car stays
    vetoed: bool  # cancelled by the safety check, the straddle rule, or too slow to change
    veto_reason: str = ""
    target_lane: int = -1


@dataclass(slots=True)
class ControllerStats:
    frames: int = 0
    held_frames: int = 0  # frames answered with the points left, not re-planned
    decisions: int = 0
    lane_changes: int = 0  # lane changes started
    vetoes: int = 0
    illegal: int = 0
    resets: int = 0  # path restarted from telemetry (first frame, lost sync)
    aborts: int = 0  # lane changes turned back to the origin lane (a car came into the way)
    # re-checks at which a flight from an imminent conflict was refused: its way out was
    # predicted to trip the straddle monitor (planner/lane_change_plan.py `take_other_way`)
    flights_refused: int = 0
