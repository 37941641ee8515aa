"""`lanechange view TRACE.jsonl`: the live view's page for a recorded mock-simulator run."""

from __future__ import annotations

import argparse
from pathlib import Path

from lanechange.commands.serve import port_number
from lanechange.errors import CliError

HELP = "replay a `lanechange sim --trace` recording in the browser (play, pause, scrub)"
DESCRIPTION = """\
Serve the live view's page for a trace that `lanechange sim --trace FILE` recorded, so a run
(a collision in CI, say) can be looked at afterwards: the bird's-eye view around the ego with
the traffic, the path the server sent and its consumed part, speed / acceleration / jerk as
the simulator's monitors read them, and the incidents it counted, with play/pause and a
timeline to scrub. The trace is the simulator's side of the run: the server's decisions,
Q-values and safety predictions are shown live only (`lanechange serve`, then open its page).

It also replays a recording of the live view (`lanechange serve --view-record FILE`), which
holds the decisions, Q-values and safety predictions as the page showed them.

The map: --map, else the one the trace names (recorded by `lanechange sim`), else the
project's generated track.

Examples:
  lanechange sim --laps 1 --trace run.jsonl
  lanechange view run.jsonl              # then open http://127.0.0.1:4568/
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("trace", type=Path, metavar="TRACE.jsonl", help="a `sim --trace` file")
    parser.add_argument(
        "--map", type=Path, metavar="PATH", help="highway_map.csv of the run (default: the trace's)"
    )
    parser.add_argument("--host", default="127.0.0.1", help="address (default 127.0.0.1)")
    parser.add_argument("--port", type=port_number, default=4568, help="port (default 4568)")


def _map_path(args: argparse.Namespace, recorded: object) -> Path | None:
    if args.map is not None:
        return Path(args.map)
    if isinstance(recorded, str) and recorded:
        path = Path(recorded)
        if not path.is_file():
            raise CliError(f"the trace was recorded on {path}, which is not here: pass --map PATH")
        return path
    return None


def run(args: argparse.Namespace) -> int:
    from bridge.replay import ReplayApp, ReplayServer, TraceError, load_trace
    from bridge.server import BridgeStartError
    from lanechange.policies import load_track

    try:
        replay = load_trace(args.trace)
    except TraceError as error:
        raise CliError(str(error)) from None
    if replay.track is not None and args.map is None:
        track = None  # a live-view recording carries its lane lines
    else:
        track = load_track(_map_path(args, replay.run.get("map")))
    app = ReplayApp(replay, track, args.trace.name)
    try:
        server = ReplayServer(app, args.host, args.port)
    except BridgeStartError as error:
        raise CliError(str(error)) from None
    print(
        f"replay of {args.trace} ({replay.end_s - replay.start_s:.1f} s, {len(replay.frames)} "
        f"frames): open {server.url} (Ctrl-C to stop)",
        flush=True,
    )
    server.run()
    return 0
