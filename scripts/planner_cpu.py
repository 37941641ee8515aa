"""Planner CPU time per frame, without the simulator: record the telemetry of closed-loop laps,
then replay it through fresh controllers and time only the planner.

A controller fed the frames its own earlier run produced answers the same controls (the planner
is deterministic), so the replay is the closed loop's planner work alone, and a control hash per
case shows that two trees plan the same bits. CPU time (`time.process_time`), best of --repeat,
so that a shared machine's other jobs count less than in wall time. Compare two trees by running
this in each, alternately:

    PYTHONPATH=/path/to/tree python scripts/planner_cpu.py
"""

from __future__ import annotations

import argparse
import hashlib
import struct
import sys
import time
from pathlib import Path

REAL_MAP = Path(__file__).resolve().parents[2] / "shared" / "udacity" / "highway_map.csv"


def record(policy: str, map_path: Path | None, traffic: str, ticks: int, frames: int) -> list:
    from agent.rollout import make_controller
    from agent.sim_telemetry import sim_telemetry
    from mock_sim.api import MockSim

    controller = make_controller(policy, map_path, 0)
    sim = MockSim(map_path, traffic, 0)
    sim.reset(0)
    out = []
    for _ in range(frames):
        telemetry = sim_telemetry(sim)
        out.append(telemetry)
        control = controller.on_telemetry(telemetry)
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks)
    return out


def replay(policy: str, map_path: Path | None, recorded: list, repeat: int) -> tuple[float, str]:
    """(best CPU ms per frame, hash of the controls)."""
    from agent.rollout import make_controller

    best = float("inf")
    digest = ""
    for r in range(repeat):
        controller = make_controller(policy, map_path, 0)
        controls = []
        start = time.process_time()
        for telemetry in recorded:
            controls.append(controller.on_telemetry(telemetry))
        best = min(best, time.process_time() - start)
        if r == 0:
            h = hashlib.sha256()
            for c in controls:
                h.update(struct.pack(f"{len(c.next_x)}d", *c.next_x))
                h.update(struct.pack(f"{len(c.next_y)}d", *c.next_y))
            digest = h.hexdigest()[:16]
    return 1000.0 * best / len(recorded), digest


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python scripts/planner_cpu.py", description=__doc__)
    parser.add_argument("--frames", type=int, default=4000, help="frames per case (default 4000)")
    parser.add_argument("--repeat", type=int, default=3, help="replays per case (default 3)")
    args = parser.parse_args(argv)
    real = REAL_MAP if REAL_MAP.is_file() else None
    if real is None:
        print(f"real map not found at {REAL_MAP}: generated track only", file=sys.stderr)
    cases = [
        ("rule-based", None, "udacity", 1),
        ("random", real, "dense", 1),
        ("rule-based", real, "udacity", 3),
    ]
    print(f"{'policy':<11} {'map':<9} {'traffic':<8} K  CPU ms/frame  controls")
    for policy, map_path, traffic, ticks in cases:
        recorded = record(policy, map_path, traffic, ticks, args.frames)
        ms, digest = replay(policy, map_path, recorded, args.repeat)
        name = "real" if map_path is not None else "generated"
        print(f"{policy:<11} {name:<9} {traffic:<8} {ticks}  {ms:12.4f}  {digest}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
