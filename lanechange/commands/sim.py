"""`lanechange sim`: drive a server with the headless mock simulator and summarise the laps."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from lanechange.errors import CliError

HELP = "drive a server with the headless mock simulator (the Udacity Term 3 stand-in)"
DESCRIPTION = """\
Connect to a server the way the Udacity Term 3 simulator does
(ws://HOST:PORT/socket.io/?EIO=4&transport=websocket, no Origin, lock-step telemetry) and drive
N laps, then print a summary table: speed, lane changes, distance, incidents (ground truth of
the simulator's monitors: max acceleration 10 m/s^2, max jerk 10 m/s^3, speed over 50 MPH,
outside of lane, collisions; each counted once per event).

Lock-step (--ticks-per-cycle K, default 1) runs as fast as the server answers; --realtime paces
the physics at 50 Hz like the real simulator. Where the real simulator would silently stall
(strings or NaN in next_x, missing next_y, unknown events) the mock stalls too and prints one
line saying why, so it doubles as a protocol checker for any server.

Examples:
  lanechange sim --laps 1
  lanechange sim --url ws://127.0.0.1:4567 --traffic dense --json laps.json --trace ticks.jsonl
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--url", default="ws://127.0.0.1:4567", help="server (host and port)")
    parser.add_argument("--laps", type=int, default=1, help="laps to drive (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="traffic seed (default 0)")
    parser.add_argument(
        "--traffic", default="udacity", help="traffic profile: udacity (default) or dense"
    )
    parser.add_argument("--map", type=Path, metavar="PATH", help="a highway_map.csv file")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument(
        "--ticks-per-cycle",
        type=int,
        default=1,
        metavar="K",
        help="physics ticks per telemetry cycle, lock-step as fast as possible (default 1)",
    )
    pace.add_argument("--realtime", action="store_true", help="pace physics at 50 Hz")
    parser.add_argument("--json", type=Path, metavar="OUT", help='write {"laps": [...]} here')
    parser.add_argument("--trace", type=Path, metavar="OUT", help="write one JSON line per tick")
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="keep retrying an unreachable server this long (default 10 s)",
    )
    parser.add_argument(
        "--stall-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="stop when the server sends nothing for this long (default 5 s)",
    )
    parser.add_argument("--max-wall", type=float, metavar="S", help="stop after this wall time")


def _print_table(laps: list[dict[str, Any]], wall_s: float) -> None:
    from lanechange.report import lap_table

    print(lap_table(laps))
    sim_s = sum(lap["sim_time_s"] for lap in laps)
    factor = sim_s / wall_s if wall_s > 0 else 0.0
    print(f"wall {wall_s:.1f} s, {factor:.1f}x real time")
    for lap in laps:
        if not lap["completed_lap"]:
            print(f"stopped early: {lap.get('end_reason', '')}")


def run(args: argparse.Namespace) -> int:
    from mock_sim.api import MockSim
    from mock_sim.client import ClientOptions, SimClientError, last_run_stats, run_laps

    if args.laps < 1:
        raise CliError(f"--laps must be >= 1, got {args.laps}")
    if args.ticks_per_cycle < 1:
        raise CliError(f"--ticks-per-cycle must be >= 1, got {args.ticks_per_cycle}")
    from lanechange.outputs import check_writable

    for option, path in (("--json", args.json), ("--trace", args.trace)):
        if path is not None:
            check_writable(path.parent, option)  # before the lap, not after it
    try:
        sim = MockSim(map_path=args.map, traffic=args.traffic, seed=args.seed)
    except (OSError, ValueError) as error:
        raise CliError(f"cannot set up the mock simulator: {error}") from error

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    def on_progress(s: MockSim) -> None:
        lap = s.lap_summary()
        print(
            f"sim: {s.sim_time_s:.0f} s simulated, {s.laps_completed}/{args.laps} laps done, "
            f"current lap {lap['distance_m']:.0f} m",
            file=sys.stderr,
            flush=True,
        )

    options = ClientOptions(
        connect_timeout_s=args.connect_timeout,
        stall_timeout_s=args.stall_timeout,
        log=log,
        progress=on_progress,
    )
    start = time.monotonic()
    try:
        laps = run_laps(
            args.url,
            laps=args.laps,
            ticks_per_cycle=args.ticks_per_cycle,
            realtime=args.realtime,
            trace_path=args.trace,
            max_wall_s=args.max_wall,
            options=options,
            sim=sim,
        )
    except SimClientError as error:
        raise CliError(str(error)) from error
    except OSError as error:
        raise CliError(f"cannot write output: {error}") from error
    wall = time.monotonic() - start
    _print_table(laps, wall)
    stats = last_run_stats()
    if stats.get("stall_reasons"):
        print(f"protocol problems seen: {len(stats['stall_reasons'])}", file=sys.stderr)
    if args.json:
        try:
            args.json.write_text(json.dumps({"laps": laps, "stats": stats}, indent=2) + "\n")
        except OSError as error:
            raise CliError(f"cannot write {args.json}: {error}") from error
    return 0 if laps and all(lap["completed_lap"] for lap in laps) else 1
