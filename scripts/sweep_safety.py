"""Soundness sweep of the safety check: closed-loop laps of the mock simulator, every policy
through the controller, on the settings a user meets.

For each policy, lap i uses: the real map for even i, the generated track for odd i; udacity
traffic for i // 2 even, dense for odd; 1 tick per frame for i // 4 even, 3 for odd; and
simulator (and policy) seed SWEEP_SEED_BASE + i (--seed-base), a range that no test,
evaluation, training or diagnosis uses. A lap passes when it completes with no collision and
no monitor incident.

Each collision is classified from the ground truth at its first tick: the ego mid-change, the
ego running into a car ahead, or the ego rear-ended while keeping its lane (in dense traffic
usually the traffic model driving into a stopped queue, an artefact of the mock's traffic).

    python scripts/sweep_safety.py                      # the full sweep (long: hours)
    python scripts/sweep_safety.py --laps 16 --policies random,adversarial --jobs 2
    python scripts/sweep_safety.py --jobs 2 --telemetry direct   # the same laps, ~4x sooner

Each frame goes through the wire's reference path by default (printed, parsed and validated by
pydantic, as a socket delivers it); `--telemetry direct` drives the laps as `run_lap` does
(agent/rollout.py `FrameDriver`: the same values built in process, held equal to the wire's in
tests/mock_sim/test_telemetry_direct.py, and a held frame answered from the path's head), so
every lap is the same, about 4 times sooner.

Writes one JSON line per lap to --out (default runs/sweep_safety/laps.jsonl) and a Markdown
summary beside it (.md). Not run in CI.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

# Each range is used once for a claim, then it is looked at: 3_000_000 + i while the check and
# the traffic were being fixed (round two); 4_000_000 + i for round three's sweep, whose four
# collisions were then traced and fixed (braking for a braking leader mid-change); 6_000_000 + i
# for that fix's sweep, whose one incident (out_of_lane, random #24) was traced and fixed (the
# straddle rule in the simulator's d). 7_000_000 + i was round four's final sweep (3 collisions
# traced: the start rule for a car that may brake fully, far-lane cars that may start cutting
# in); 8_500_000 + i the dense cells run while those were fixed; 9_000_000 + i (164 laps) found
# two more (the room to stop on a way back); 9_500_000 + i is round five's claim. 10_000_000 + i
# was round six's claim (1 collision, traced in round seven: the turn count), 10_500_000 + i
# round seven's first sweep (1 collision, lap 74: no holding mid-change), 11_000_000 + i
# round seven's claim, 12_000_000 + i round twelve's, on a new host, and 13_000_000 + i round
# thirteen's. Round fourteen looked at the 1-tick cells of 14_500_000 + i and 15_000_000 + i
# (held frames against the default: the start-from-rest fault, lap 15000010), and claimed
# 14_000_000 + i. Round fifteen claimed 16_000_000 + i and swept the 1-tick cells of
# 16_500_000 + i (random and adversarial, held frames against every frame planned). A later
# claim should pick a range nobody has looked at with --seed-base.
SWEEP_SEED_BASE = 9_500_000
DEFAULT_LAPS = {"random": 100, "adversarial": 100, "rule-based": 24, "rule-based-dqn": 24}
MAX_SIM_S = 900.0
REAL_MAP = Path(__file__).resolve().parents[1].parent / "shared" / "udacity" / "highway_map.csv"


def lap_spec(
    policy: str, i: int, real_map: Path | None, seed_base: int = SWEEP_SEED_BASE
) -> dict[str, Any]:
    use_real = i % 2 == 0 and real_map is not None
    return {
        "policy": policy,
        "index": i,
        "map": str(real_map) if use_real else None,
        "traffic": "udacity" if (i // 2) % 2 == 0 else "dense",
        "ticks": 1 if (i // 4) % 2 == 0 else 3,
        "seed": seed_base + i,
    }


def _classify(world: Any, controller: Any) -> str:
    """Who hit whom, from the ground truth: the car whose box touched the ego's (the world's
    latest contact), where it was against the ego's heading, and whether either was moving
    across lanes."""
    car = world.last_collider
    if car is None:
        return "unknown"
    tr = world.traffic
    ego = world.ego_state()
    dx, dy = float(tr.x[car]) - ego["x_m"], float(tr.y[car]) - ego["y_m"]
    along = dx * math.cos(ego["yaw_rad"]) + dy * math.sin(ego["yaw_rad"])
    centre = 2.0 + 4.0 * min(2, max(0, int(ego["d_m"] // 4.0)))
    ego_moving_across = controller.lane_change_active or abs(ego["d_m"] - centre) >= 1.0
    car_moving_across = abs(float(tr.lat_target[car]) - float(tr.lat[car])) > 1e-9
    if ego_moving_across:
        return "ego mid-change"
    if car_moving_across:
        return "car cutting in" if along > 0.0 else "car changing lanes behind"
    if along > 0.0:
        return "ego into a car ahead"
    return "rear-ended keeping its lane"


def run_one(spec: dict[str, Any]) -> dict[str, Any]:
    """One lap; the lap summary, the controller's counters and each collision's class."""
    import logging

    from agent.rollout import FrameDriver
    from agent.sim_telemetry import wire_telemetry
    from lanechange.policies import make_controller_factory
    from mock_sim.api import MockSim

    logging.getLogger("planner").setLevel(logging.WARNING)
    map_path = Path(spec["map"]) if spec["map"] else None
    controller = make_controller_factory(spec["policy"], map_path, seed=spec["seed"])()
    sim = MockSim(map_path, spec["traffic"], spec["seed"])
    sim.reset(spec["seed"])
    started = time.perf_counter()
    classes: list[str] = []
    max_ticks = int(MAX_SIM_S / 0.02)
    # direct: run_lap's frames (held frames answered from the path's head); wire: every frame
    # printed, parsed and validated by pydantic, as a socket delivers it.
    step = FrameDriver(controller, sim).step if spec.get("telemetry") == "direct" else None
    while not sim.lap_completed and sim.ticks < max_ticks:
        if step is not None:
            step(spec["ticks"])
        else:
            control = controller.on_telemetry(wire_telemetry(sim))
            sim.apply_control(control.next_x, control.next_y)
            sim.advance(spec["ticks"])
        if sim.ego_collided_since_last_check():
            classes.append(_classify(sim.world, controller))
    summary = sim.lap_summary()
    stats = controller.stats
    out = dict(spec)
    out.update(
        {
            "completed_lap": summary["completed_lap"],
            "incidents": summary["incidents"],
            "avg_speed_mph": round(summary["avg_speed_mph"], 3),
            "lane_changes": summary["lane_changes"],
            "sim_time_s": round(summary["sim_time_s"], 2),
            "decisions": stats.decisions,
            "vetoes": stats.vetoes,
            "aborts": stats.aborts,
            "flights_refused": stats.flights_refused,
            "collision_classes": classes,
            "wall_s": round(time.perf_counter() - started, 1),
        }
    )
    return out


def summarise(laps: Sequence[dict[str, Any]]) -> str:
    """Markdown: per policy and setting, laps, completed, collisions (by class), incidents."""
    header = (
        "| policy | map | traffic | ticks | laps | completed | collisions | other incidents |"
        " vetoes / lap | aborts / lap | avg MPH |"
    )
    lines = [header, "|" + "|".join("---" for _ in range(header.count("|") - 1)) + "|"]
    groups: dict[tuple[str, str, str, int], list[dict[str, Any]]] = {}
    for lap in laps:
        key = (lap["policy"], "real" if lap["map"] else "generated", lap["traffic"], lap["ticks"])
        groups.setdefault(key, []).append(lap)
    for (policy, map_name, traffic, ticks), rows in sorted(groups.items()):
        n = len(rows)
        collisions = sum(r["incidents"]["collision"] for r in rows)
        others = sum(sum(r["incidents"].values()) - r["incidents"]["collision"] for r in rows)
        kinds: dict[str, int] = {}
        for r in rows:
            for c in r["collision_classes"]:
                kinds[c] = kinds.get(c, 0) + 1
        detail = ", ".join(f"{k}: {v}" for k, v in sorted(kinds.items()))
        lines.append(
            f"| {policy} | {map_name} | {traffic} | {ticks} | {n} | "
            f"{sum(r['completed_lap'] for r in rows)} | {collisions}"
            f"{f' ({detail})' if detail else ''} | {others} | "
            f"{sum(r['vetoes'] for r in rows) / n:.1f} | "
            f"{sum(r['aborts'] for r in rows) / n:.1f} | "
            f"{sum(r['avg_speed_mph'] for r in rows) / n:.2f} |"
        )
    totals = {}
    for lap in laps:
        t = totals.setdefault(lap["policy"], [0, 0, 0, 0])
        t[0] += 1
        t[1] += int(lap["completed_lap"])
        t[2] += lap["incidents"]["collision"]
        t[3] += sum(lap["incidents"].values()) - lap["incidents"]["collision"]
    lines.append("")
    for policy, (n, done, coll, other) in sorted(totals.items()):
        lines.append(
            f"- {policy}: {n} laps, {done} completed, {coll} collisions, "
            f"{other} other monitor incidents"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument(
        "--policies",
        default=",".join(DEFAULT_LAPS),
        help=f"comma-separated policies (default: {','.join(DEFAULT_LAPS)})",
    )
    parser.add_argument(
        "--laps",
        type=int,
        default=None,
        help="laps per policy (default: 100 for random and adversarial, 24 for the others)",
    )
    parser.add_argument(
        "--indices",
        default=None,
        help="comma-separated lap indices instead of 0..laps-1 (2,3,6,7: the dense cells)",
    )
    parser.add_argument(
        "--seed-base",
        type=int,
        default=SWEEP_SEED_BASE,
        help=f"lap i runs on seed BASE + i (default: {SWEEP_SEED_BASE}, a range not tuned on)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default: 1)")
    parser.add_argument(
        "--telemetry",
        choices=("wire", "direct"),
        default="wire",
        help="each frame printed, parsed and validated as the wire carries it (default), or "
        "the same values built in process (the same laps, about 4x sooner)",
    )
    parser.add_argument("--real-map", type=Path, default=REAL_MAP, help="highway_map.csv")
    parser.add_argument("--out", type=Path, default=Path("runs/sweep_safety/laps.jsonl"))
    args = parser.parse_args(argv)
    real = args.real_map if args.real_map.is_file() else None
    if real is None:
        print(f"sweep: real map {args.real_map} not found: generated track only", file=sys.stderr)
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    counts = {p: args.laps if args.laps is not None else DEFAULT_LAPS.get(p, 24) for p in policies}
    # Interleaved (lap 0 of every policy, then lap 1, ...): a sweep cut short stays balanced.
    if args.indices:
        try:
            chosen = [int(x) for x in args.indices.split(",") if x.strip()]
        except ValueError:
            print(f"sweep: --indices must be integers, got {args.indices!r}", file=sys.stderr)
            return 2
        specs = [lap_spec(p, i, real, args.seed_base) for i in chosen for p in policies]
    else:
        specs = [
            lap_spec(p, i, real, args.seed_base)
            for i in range(max(counts.values(), default=0))
            for p in policies
            if i < counts[p]
        ]
    for spec in specs:
        spec["telemetry"] = args.telemetry
    args.out.parent.mkdir(parents=True, exist_ok=True)
    laps: list[dict[str, Any]] = []
    started = time.perf_counter()
    with args.out.open("w") as sink, ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(run_one, spec) for spec in specs]
        for done, future in enumerate(as_completed(futures), start=1):
            lap = future.result()
            laps.append(lap)
            sink.write(json.dumps(lap) + "\n")
            sink.flush()
            bad = "" if lap["completed_lap"] and not sum(lap["incidents"].values()) else "  <-- "
            print(
                f"[{done}/{len(specs)} {time.perf_counter() - started:.0f} s] {lap['policy']} "
                f"#{lap['index']} {'real' if lap['map'] else 'gen'} {lap['traffic']} "
                f"K={lap['ticks']}: done={lap['completed_lap']} "
                f"incidents={ {k: v for k, v in lap['incidents'].items() if v} } "
                f"{lap['collision_classes']}{bad}",
                file=sys.stderr,
                flush=True,
            )
    table = summarise(laps)
    args.out.with_suffix(".md").write_text(table + "\n")
    print(table)
    failed = [lap for lap in laps if not lap["completed_lap"] or sum(lap["incidents"].values())]
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
