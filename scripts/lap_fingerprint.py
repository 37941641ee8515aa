"""Lap fingerprint: a hash of every control the planner answers over closed-loop laps.

Proves that a planner change leaves its outputs bit for bit unchanged: run it on two trees
and compare the printed hashes (one per lap, and one over all laps).

    PYTHONPATH=/work/main python scripts/lap_fingerprint.py > before.txt
    PYTHONPATH=$PWD       python scripts/lap_fingerprint.py > after.txt
    diff before.txt after.txt

Each lap is driven like `agent.rollout.run_lap` (mock simulator in-process, same seed, the
same frames, `agent.rollout.FrameDriver`; `--full-frames`: the whole telemetry and control on
every frame, which must print the same hashes); every frame's next_x and next_y are hashed as
IEEE-754 doubles, together with the frame count. The matrix: rule-based full laps on the
generated and the real map, udacity and dense traffic, 1 and 3 ticks per frame, seeds 0 and
1; plus shorter laps of the random and adversarial policies (many vetoes, aborts and
re-checks), which exercise the safety check far more than the rule-based one.
"""

from __future__ import annotations

import argparse
import hashlib
import struct
import sys
import time
from pathlib import Path

REAL_MAP = Path(__file__).resolve().parents[2] / "shared" / "udacity" / "highway_map.csv"


def lap_hash(
    policy: str,
    map_path: Path | None,
    traffic: str,
    seed: int,
    ticks: int,
    max_sim_s: float,
    full_frames: bool = False,
) -> tuple[str, int, str]:
    from agent.rollout import FrameDriver, make_controller
    from mock_sim.api import MockSim

    controller = make_controller(policy, map_path, seed)
    sim = MockSim(map_path, traffic, seed)
    sim.reset(seed)
    max_ticks = int(max_sim_s / 0.02)
    digest = hashlib.sha256()
    frames = 0
    step = FrameDriver(controller, sim, full_frames).step
    while not sim.lap_completed and sim.ticks < max_ticks:
        control = step(ticks)
        n = len(control.next_x)
        digest.update(struct.pack(f"<i{n}d{n}d", n, *control.next_x, *control.next_y))
        frames += 1
    st = controller.stats
    stats = (
        f"dec={st.decisions} lc={st.lane_changes} veto={st.vetoes} abort={st.aborts} "
        f"reset={st.resets} coll={sim.collisions}"
    )
    return digest.hexdigest()[:16], frames, stats


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="seed 0 only, shorter laps")
    parser.add_argument(
        "--full-frames",
        action="store_true",
        help="build every frame's telemetry and parse every control, held frames too "
        "(run_lap answers a held frame from the path's head alone); the hashes must not change",
    )
    args = parser.parse_args()
    maps: list[Path | None] = [None, REAL_MAP] if REAL_MAP.is_file() else [None]
    if len(maps) == 1:
        print(f"real map not found at {REAL_MAP}: generated map only", file=sys.stderr)
    seeds = (0,) if args.quick else (0, 1)
    full_s = 120.0 if args.quick else 900.0
    short_s = 60.0 if args.quick else 150.0
    runs = []
    for traffic in ("udacity", "dense"):
        for map_path in maps:
            for ticks in (1, 3):
                for seed in seeds:
                    runs.append(("rule-based", map_path, traffic, seed, ticks, full_s))
                    for policy in ("random", "adversarial"):
                        runs.append((policy, map_path, traffic, seed, ticks, short_s))
    total = hashlib.sha256()
    started = time.perf_counter()
    for policy, map_path, traffic, seed, ticks, max_s in runs:
        h, frames, stats = lap_hash(policy, map_path, traffic, seed, ticks, max_s, args.full_frames)
        total.update(h.encode())
        name = "real" if map_path is not None else "generated"
        print(f"{policy:<11} {name:<9} {traffic:<7} K={ticks} seed={seed} {frames:>6} {h} {stats}")
        sys.stdout.flush()
    print(f"ALL {total.hexdigest()[:16]}")
    print(f"(wall {time.perf_counter() - started:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
