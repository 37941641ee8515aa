"""`lanechange serve`: the server the Udacity simulator connects to (bridge + chosen policy)."""

from __future__ import annotations

import argparse
from pathlib import Path

from lanechange.errors import CliError

HELP = "run the server the Udacity Term 3 simulator connects to (ws://127.0.0.1:4567)"
DESCRIPTION = """\
Run the bridge: a websocket server that the Udacity CarND Term 3 simulator drives, exactly as it
drives the C++ starter. Every telemetry frame gets one path back from the chosen policy.

The simulator always dials ws://127.0.0.1:4567/socket.io/?EIO=4&transport=websocket, so:
  1. start this server first:   lanechange serve --map PATH/TO/highway_map.csv
  2. then start the simulator and pick Project 1 (Path Planning).
The simulator reconnects by itself, so the server may also be restarted while it runs.

--map: the real simulator needs the highway_map.csv of your Udacity checkout
(CarND-Path-Planning-Project/data/highway_map.csv). Without --map the project's own generated
track is loaded, which only fits `lanechange sim`; if the simulator's positions do not fit the
loaded map, the server says so in one line and does not drive.

Simulator on Windows, this server in WSL or Docker: forward port 4567 to the host's 127.0.0.1.
Numbers with decimal commas (a non-English locale) break the simulator's JSON: start it with
LC_ALL=C or LANG=en_US.UTF-8, or set Windows' regional format to English (United States).

Health and counters: GET http://127.0.0.1:4567/healthz (JSON).
"""

DEFAULT_POLICY = "rule-based"


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, got {value}")
    return value


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; 0.0.0.0 only inside a container)",
    )
    parser.add_argument(
        "--port", type=_port, default=4567, help="port (default 4567, the simulator's)"
    )
    parser.add_argument(
        "--map",
        type=Path,
        metavar="PATH",
        help="highway_map.csv of the track the simulator drives (default: the generated track)",
    )
    parser.add_argument(
        "--policy",
        default=DEFAULT_POLICY,
        metavar="NAME",
        help=f"decision policy, e.g. keep-lane, rule-based, random (default {DEFAULT_POLICY})",
    )
    parser.add_argument(
        "--model", type=Path, metavar="PATH", help="trained model file, for the DQN policies"
    )
    parser.add_argument(
        "--max-connections",
        type=_positive,
        default=4,
        help="open websockets allowed at once; one more gets HTTP 503 (default 4)",
    )
    parser.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="also accept this Origin header (repeatable); by default any Origin is refused, "
        "so web pages cannot drive the car (the simulator sends none)",
    )


def run(args: argparse.Namespace) -> int:
    # Heavy imports here, so `lanechange --help` stays fast.
    from bridge.server import BridgeStartError, run_server
    from bridge.settings import BridgeSettings

    try:
        from lanechange import policies  # the composition of planner (and agent) policies
    except ModuleNotFoundError as error:
        if error.name != "lanechange.policies":
            raise
        raise CliError("no policies are installed (lanechange/policies.py is missing)") from None

    try:
        factory = policies.make_controller_factory(
            policy=args.policy, map_path=args.map, model_path=args.model
        )
    except CliError:
        raise
    except (ValueError, OSError) as error:
        raise CliError(str(error).splitlines()[0] if str(error) else repr(error)) from None
    settings = BridgeSettings(
        host=args.host,
        port=args.port,
        max_connections=args.max_connections,
        allowed_origins=tuple(args.allow_origin or ()),
        uvicorn_log_level="info" if getattr(args, "verbose", False) else "warning",
    )
    try:
        run_server(settings, factory)
    except BridgeStartError as error:
        raise CliError(str(error)) from None
    return 0
