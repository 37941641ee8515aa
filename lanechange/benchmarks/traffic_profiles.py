"""Traffic profile figures for the README (issue 9): drive rule-based laps on each profile.

Per frame (every 3 ticks) it records the cars on the road (active and within 200 m of the
ego), their mean speed, and whether the ego is blocked (a car ahead in the ego's lane within
30 m that is slower than the ego's 22 m/s cruise, the planner's speed target). Prints one
row per profile; not part of `lanechange bench` (it takes minutes).

    python -m lanechange.benchmarks.traffic_profiles --map ../shared/udacity/highway_map.csv
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

BLOCK_AHEAD_M = 30.0
CRUISE_MPS = 22.0
NEAR_M = 200.0


def profile_stats(map_path: Path | None, traffic: str, seeds: Sequence[int]) -> dict[str, Any]:
    from agent.rollout import make_controller
    from mock_sim.api import MockSim
    from planner.messages import Telemetry

    on_road: list[int] = []
    speeds: list[float] = []
    blocked = 0
    frames = 0
    laps: list[dict[str, Any]] = []
    for seed in seeds:
        controller = make_controller("rule-based", map_path, seed)
        sim = MockSim(map_path, traffic, seed)
        w = sim.world
        tr = w.traffic
        while not sim.lap_completed and sim.ticks < 45000:
            telemetry = Telemetry.model_validate(sim.telemetry())
            control = controller.on_telemetry(telemetry)
            sim.apply_control(control.next_x, control.next_y)
            sim.advance(3)
            s, lat = tr.current_s_lat()
            near = tr.active & (np.hypot(tr.x - w.x, tr.y - w.y) < NEAR_M)
            on_road.append(int(near.sum()))
            if near.any():
                speeds.append(float(tr.v[near].mean()))
            ahead = (s - w.s) % sim.track.max_s
            in_lane = near & (np.abs(lat - w.d) < 2.0) & (ahead > 0) & (ahead < BLOCK_AHEAD_M)
            blocked += bool(np.any(tr.v[in_lane] < CRUISE_MPS))
            frames += 1
        laps.append(sim.lap_summary())
    return {
        "traffic": traffic,
        "laps": len(laps),
        "completed": sum(bool(lap["completed_lap"]) for lap in laps),
        "cars_on_road": statistics.fmean(on_road),
        "traffic_speed_mps": statistics.fmean(speeds) if speeds else 0.0,
        "ego_blocked_share": blocked / max(frames, 1),
        "ego_mph": statistics.fmean(lap["avg_speed_mph"] for lap in laps),
        "lane_changes": statistics.fmean(lap["lane_changes"] for lap in laps),
        "collisions": sum(int(lap["collisions"]) for lap in laps),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--map", type=Path, default=None, help="highway_map.csv (default: generated)"
    )
    parser.add_argument("--laps", type=int, default=3, help="rule-based laps per profile")
    parser.add_argument("--seed", type=int, default=900, help="first simulator seed")
    args = parser.parse_args(argv)
    seeds = range(args.seed, args.seed + args.laps)
    for traffic in ("udacity", "dense"):
        row = profile_stats(args.map, traffic, seeds)
        print(
            f"{row['traffic']:<8} laps {row['completed']}/{row['laps']}  "
            f"cars on road {row['cars_on_road']:.1f}  "
            f"traffic speed {row['traffic_speed_mps']:.1f} m/s  "
            f"ego blocked {100 * row['ego_blocked_share']:.0f}% of frames  "
            f"ego {row['ego_mph']:.1f} MPH, {row['lane_changes']:.1f} lane changes/lap, "
            f"{row['collisions']} collisions",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
