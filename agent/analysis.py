"""Where a lap loses time against the free road: the measurement behind the learning work.

The free-road ceiling is a lap driven by the same controller with the sensor fusion emptied
before it reaches the planner (the mock's traffic still drives, but the ego neither sees nor
brakes for it): the fastest lap the speed controller, the curve envelope and the start allow.
Its speed profile v_free(x) over lap distance x is the reference.

A lap with traffic then loses, in each frame of dt seconds at speed v, dt * (1 - v / v_free(x))
seconds against the free road (their sum is the lap time minus the free lap's time). Each
frame's loss is put in one bucket, judged on that frame's scene:

- changing: a lane change is under way;
- blocked, vetoed: a car ahead in the ego's lane within FOLLOW_M holds it below the free speed,
  and the safety check vetoed a change in the last VETO_WINDOW_S;
- blocked, better lane: the same, no recent veto, and a neighbour lane's car ahead is at least
  BETTER_LANE_M further away (or the lane is empty to the scene's range): a change the policy
  did not ask for;
- blocked, boxed in: blocked with no such lane;
- other: the rest (speeding back up after a block, small speed differences).

A change "did not pay" when the mean speed over the CHANGE_PAYOFF_S after it began is below the
mean over the same time before the decision. `python -m agent.analysis` prints the table.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.rollout import DEFAULT_MAX_SIM_S, load_track
from mock_sim.api import MockSim
from planner.actions import Action, Policy
from planner.config import PlannerConfig
from planner.lane_controller import LaneChangeController
from planner.messages import Telemetry
from planner.policies import KeepLanePolicy, RuleBasedPolicy

MPH_TO_MPS = 0.44704
DT_S = 0.02
FOLLOW_M = 45.0  # a leader this close governs the speed controller (about 2 s at 49 MPH)
SLOW_MARGIN_MPS = 0.5  # below v_free by more than this counts as held back
VETO_WINDOW_S = 3.0
BETTER_LANE_M = 30.0
CHANGE_PAYOFF_S = 10.0
BUCKETS = ("changing", "blocked_vetoed", "blocked_better_lane", "blocked_boxed_in", "other")


@dataclass
class LapTrace:
    """One lap, frame by frame: lap distance, sim time and speed, plus the loss buckets."""

    distance_m: list[float] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)
    speed_mps: list[float] = field(default_factory=list)
    lost_s: dict[str, float] = field(default_factory=lambda: dict.fromkeys(BUCKETS, 0.0))
    change_times_s: list[float] = field(default_factory=list)
    decisions: int = 0
    vetoes: int = 0
    summary: dict[str, Any] = field(default_factory=dict)


def _policy(name: str, model_path: Path | None) -> tuple[Policy, bool]:
    if name in ("dqn", "rule-based-dqn"):
        from agent.policy import DQNPolicy

        return DQNPolicy.from_file(model_path), name == "rule-based-dqn"
    if name == "rule-based":
        return RuleBasedPolicy(), True
    if name == "keep-lane":
        return KeepLanePolicy(), True
    raise ValueError(f"unknown policy {name!r}; choose keep-lane, rule-based, dqn, rule-based-dqn")


def drive(
    policy: Policy,
    map_path: Path | None,
    traffic: str,
    seed: int,
    ticks_per_cycle: int,
    *,
    safety_check: bool = True,
    blind: bool = False,
    free: tuple[np.ndarray, np.ndarray] | None = None,
    max_sim_s: float = DEFAULT_MAX_SIM_S,
) -> LapTrace:
    """Drive one lap; `blind` empties the sensor fusion (the free-road lap); with `free`
    (distance, speed profile of the free lap) each frame's loss is bucketed."""
    controller = LaneChangeController(
        load_track(map_path), policy, PlannerConfig(), safety_check=safety_check
    )
    sim = MockSim(map_path, traffic, seed)
    sim.reset(seed)
    trace = LapTrace()
    last_veto_s = -1e9
    dt = ticks_per_cycle * DT_S
    max_ticks = int(max_sim_s / DT_S)
    while not sim.lap_completed and sim.ticks < max_ticks:
        raw = sim.telemetry()
        if blind:
            raw["sensor_fusion"] = []
        telemetry = Telemetry.model_validate(raw)
        before = controller.stats.decisions
        control = controller.on_telemetry(telemetry)
        decision = controller.last_decision
        if controller.stats.decisions > before and decision is not None:
            trace.decisions += 1
            if decision.vetoed:
                trace.vetoes += 1
                last_veto_s = sim.sim_time_s
            if decision.action_taken != Action.KEEP:
                trace.change_times_s.append(sim.sim_time_s)
        x, v = float(sim.world.distance_m), telemetry.speed_mph * MPH_TO_MPS
        trace.distance_m.append(x)
        trace.time_s.append(sim.sim_time_s)
        trace.speed_mps.append(v)
        if free is not None and controller.scene is not None:
            v_free = float(np.interp(x, free[0], free[1]))
            if v_free > 1.0:
                bucket = _bucket(controller, v, v_free, sim.sim_time_s - last_veto_s)
                trace.lost_s[bucket] += dt * (1.0 - v / v_free)
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks_per_cycle)
    trace.summary = sim.lap_summary()
    return trace


def _bucket(controller: LaneChangeController, v: float, v_free: float, since_veto_s: float) -> str:
    scene = controller.scene
    assert scene is not None
    if controller.lane_change_active:
        return "changing"
    own = scene.leader(scene.ego_lane)
    if own is None or own.gap_m > FOLLOW_M or v > v_free - SLOW_MARGIN_MPS:
        return "other"
    if since_veto_s <= VETO_WINDOW_S:
        return "blocked_vetoed"
    for lane in (scene.ego_lane - 1, scene.ego_lane + 1):
        if not scene.has_lane(lane):
            continue
        other = scene.leader(lane)
        if other is None or other.gap_m >= own.gap_m + BETTER_LANE_M:
            return "blocked_better_lane"
    return "blocked_boxed_in"


def unpaid_changes(trace: LapTrace, window_s: float = CHANGE_PAYOFF_S) -> int:
    """Changes whose next `window_s` were slower on average than the `window_s` before."""
    t = np.asarray(trace.time_s)
    v = np.asarray(trace.speed_mps)
    unpaid = 0
    for start in trace.change_times_s:
        before = v[(t >= start - window_s) & (t < start)]
        after = v[(t >= start) & (t < start + window_s)]
        if before.size and after.size and after.mean() < before.mean():
            unpaid += 1
    return unpaid


def free_profile(
    map_path: Path | None, ticks_per_cycle: int = 3, seed: int = 0
) -> tuple[LapTrace, tuple[np.ndarray, np.ndarray]]:
    """The free-road lap and its (distance, speed) profile."""
    lap = drive(KeepLanePolicy(), map_path, "udacity", seed, ticks_per_cycle, blind=True)
    return lap, (np.asarray(lap.distance_m), np.asarray(lap.speed_mps))


def breakdown(
    policy_name: str,
    map_path: Path | None,
    traffic: str,
    seeds: Sequence[int],
    ticks_per_cycle: int = 3,
    model_path: Path | None = None,
) -> dict[str, Any]:
    """Mean per lap over `seeds`: speed, lap time, loss per bucket, changes, vetoes, unpaid."""
    free_lap, profile = free_profile(map_path, ticks_per_cycle)
    policy, safety = _policy(policy_name, model_path)
    laps = [
        drive(policy, map_path, traffic, s, ticks_per_cycle, safety_check=safety, free=profile)
        for s in seeds
    ]
    n = len(laps)
    return {
        "policy": policy_name,
        "laps": n,
        "free_mph": free_lap.summary["avg_speed_mph"],
        "free_lap_s": free_lap.summary["sim_time_s"],
        "mph": sum(lap.summary["avg_speed_mph"] for lap in laps) / n,
        "lap_s": sum(lap.summary["sim_time_s"] for lap in laps) / n,
        "lost_s": {b: sum(lap.lost_s[b] for lap in laps) / n for b in BUCKETS},
        "changes": sum(len(lap.change_times_s) for lap in laps) / n,
        "unpaid_changes": sum(unpaid_changes(lap) for lap in laps) / n,
        "vetoes": sum(lap.vetoes for lap in laps) / n,
        "collisions": sum(lap.summary["collisions"] for lap in laps),
    }


def format_breakdown(rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table, one row per (policy, map)."""
    head = (
        "| map | policy | free-road MPH | MPH | lap s (free) | lost: changing | blocked, vetoed "
        "| blocked, better lane | blocked, boxed in | other | changes | unpaid | vetoes |"
    )
    lines = [head, "|" + "---|" * 13]
    for r in rows:
        lost = r["lost_s"]
        lines.append(
            f"| {r['map']} | {r['policy']} | {r['free_mph']:.2f} | {r['mph']:.2f} | "
            f"{r['lap_s']:.1f} ({r['free_lap_s']:.1f}) | "
            + " | ".join(f"{lost[b]:.1f}" for b in BUCKETS)
            + f" | {r['changes']:.1f} | {r['unpaid_changes']:.1f} | {r['vetoes']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m agent.analysis",
        description="Free-road ceiling and where a policy's lap loses time against it "
        "(seconds per lap, mean over the laps).",
    )
    parser.add_argument("--policy", action="append", help="default: rule-based, rule-based-dqn")
    parser.add_argument("--map", type=Path, action="append", help="map(s); default: generated")
    parser.add_argument("--traffic", default="udacity")
    parser.add_argument("--episodes", type=int, default=5, help="laps per policy (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed as in evaluate")
    parser.add_argument("--ticks-per-cycle", type=int, default=3)
    parser.add_argument("--model", type=Path, default=None, help="DQN model (default: shipped)")
    args = parser.parse_args(argv)
    import logging

    logging.getLogger("planner").setLevel(logging.WARNING)
    seeds = [1_000_000 + 1000 * args.seed + j for j in range(args.episodes)]
    rows = []
    for map_path in args.map or [None]:
        for name in args.policy or ["rule-based", "rule-based-dqn"]:
            try:
                row = breakdown(
                    name, map_path, args.traffic, seeds, args.ticks_per_cycle, args.model
                )
            except ValueError as error:
                print(f"analysis: {error}", file=sys.stderr)
                return 2
            row["map"] = "real" if map_path is not None else "generated"
            rows.append(row)
            print(format_breakdown(rows[-1:]).splitlines()[-1], file=sys.stderr, flush=True)
    print(format_breakdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
