"""`lanechange demo`: bridge + mock simulator over a real loopback websocket, one lap, a summary.

The README's main command. It starts the same server `lanechange serve` runs (on a free loopback
port), drives it with the mock simulator's websocket client exactly as `lanechange sim` would, and
prints the lap table and where the JSON summary was written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from lanechange.commands.serve import DEFAULT_POLICY

HELP = "run the bridge and the mock simulator together over loopback for one lap (the demo)"
DESCRIPTION = """\
Start the bridge on a free 127.0.0.1 port, connect the headless mock simulator to it over a real
websocket (the same wire protocol the Udacity simulator speaks), drive one lap with the best
available policy, then print a summary table and the path of the JSON summary.

Nothing needs to be installed beyond `make demo`; no simulator binary and no map file are needed
(the default track is the project's own generated highway; pass --map for the real one).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--policy",
        default=None,
        help=f"decision policy (default: {DEFAULT_POLICY}, the best one); also "
        "package.module:Name or sb3:PATH.zip",
    )
    parser.add_argument(
        "--model", type=Path, default=None, help="DQN weights (default: the shipped model)"
    )
    parser.add_argument(
        "--map", type=Path, default=None, help="highway_map.csv (default: generated track)"
    )
    parser.add_argument("--laps", type=int, default=1, help="laps to drive (default: 1)")
    parser.add_argument("--seed", type=int, default=0, help="traffic seed (default: 0)")
    parser.add_argument("--traffic", default="udacity", help="traffic model: udacity or dense")
    parser.add_argument(
        "--ticks-per-cycle",
        type=int,
        default=1,
        help="physics ticks per telemetry frame (default: 1)",
    )
    parser.add_argument(
        "--json",
        type=Path,
        default=Path("runs/demo/summary.json"),
        help="where to write the JSON summary (default: runs/demo/summary.json)",
    )


def run(args: argparse.Namespace) -> int:
    from bridge.server import BackgroundServer
    from bridge.settings import BridgeSettings
    from lanechange.errors import CliError
    from lanechange.policies import make_controller_factory
    from lanechange.report import lap_table
    from mock_sim.api import MockSim
    from mock_sim.client import ClientOptions, run_laps
    from mock_sim.traffic_config import TRAFFIC_PROFILES

    if args.laps < 1:
        raise CliError("--laps must be at least 1")
    if args.ticks_per_cycle < 1:
        raise CliError("--ticks-per-cycle must be at least 1")
    if args.traffic not in TRAFFIC_PROFILES:
        names = ", ".join(sorted(TRAFFIC_PROFILES))
        raise CliError(f"unknown traffic profile {args.traffic!r}; choose from {names}")
    policy = args.policy or DEFAULT_POLICY
    factory = make_controller_factory(policy=policy, map_path=args.map, model_path=args.model)
    settings = BridgeSettings(host="127.0.0.1", port=0)
    print(f"demo: policy {policy}, {args.laps} lap(s), traffic {args.traffic}, seed {args.seed}")
    sim = MockSim(map_path=args.map, traffic=args.traffic, seed=args.seed)

    def progress(s: MockSim) -> None:
        done = s.lap_summary()["distance_m"]
        print(f"demo: {s.sim_time_s:.0f} s simulated, {done:.0f} m into the lap", flush=True)

    options = ClientOptions(progress=progress)
    start = time.monotonic()
    with BackgroundServer(settings, factory) as server:
        print(f"demo: bridge listening on {server.url}; mock simulator connecting ...", flush=True)
        laps = run_laps(
            server.url,
            laps=args.laps,
            ticks_per_cycle=args.ticks_per_cycle,
            options=options,
            sim=sim,
        )
    wall_s = time.monotonic() - start
    print(lap_table(laps))
    sim_s = sum(lap["sim_time_s"] for lap in laps)
    print(f"demo: {sim_s:.0f} s of driving in {wall_s:.1f} s of wall time over the websocket")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    summary = {"policy": policy, "seed": args.seed, "traffic": args.traffic, "laps": laps}
    args.json.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"demo: JSON summary written to {args.json}")
    incidents = sum(sum(lap["incidents"].values()) for lap in laps)
    if incidents or not all(lap["completed_lap"] for lap in laps):
        print("demo: the lap had incidents or did not complete (see the table)", file=sys.stderr)
        return 1
    return 0
