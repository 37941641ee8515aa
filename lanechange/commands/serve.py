"""`lanechange serve`: the server the Udacity simulator connects to (bridge + chosen policy)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lanechange.arg_types import positive_int
from lanechange.errors import CliError

if TYPE_CHECKING:
    from agent.online import OnlineLearner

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

Live view: open http://127.0.0.1:4567/ in a browser (same port): a bird's-eye view around the
car, the last decisions (asked, taken, vetoed and why), the DQN's Q-values and 45x3 grid, the
safety check's predicted trajectories, speed / acceleration / jerk against the simulator's
limits and the counters. It is read-only and costs nothing while no page is open; --no-view
turns it off; --view-record FILE also writes its frames to FILE. `lanechange view FILE`
replays such a file, or a `lanechange sim --trace` recording.

Health and counters: GET http://127.0.0.1:4567/healthz (JSON): connections, frames, decisions,
vetoes, the last frame's latency (and, with --train, where learning stands). Every decision is
logged at info level (time, lane, action asked and taken, veto reason, speed), with a summary
line every 30 s (decisions, lane changes, vetoes, frame latency p50/p99).

Online learning (--train --out DIR): the rule-based DQN learns from the connected simulator:
epsilon-greedy decisions through the safety check, the paper's reward computed from telemetry,
the same DQN and split replay as `lanechange train`, one gradient step per decision, taken in a
separate learner process (frames never wait on it; if it dies, the car drives on greedily and
/healthz says learning stopped). One episode
is one lap (from the telemetry's s); after each lap DIR gets an atomic checkpoint
(checkpoints/), a metrics.csv row and model.safetensors (+ .json), which `serve --policy
rule-based-dqn --model DIR/model.safetensors` drives with. The simulator may disconnect and
reconnect at any time: the next connection continues the same learner. Examples:
  lanechange serve --train --out runs/online --map PATH/TO/highway_map.csv
  lanechange serve --train --out runs/online --model runs/train/model.safetensors
  lanechange serve --train --out runs/online --resume     # continue after a restart
"""

# The paper's method with the shipped model (agent/models/) unless --policy/--model say otherwise.
DEFAULT_POLICY = "rule-based-dqn"
TRAIN_POLICY = "rule-based-dqn"


def port_number(text: str) -> int:
    """argparse type: a TCP port, 0..65535 (0: any free port)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, got {value}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; 0.0.0.0 only inside a container)",
    )
    parser.add_argument(
        "--port", type=port_number, default=4567, help="port (default 4567, the simulator's)"
    )
    parser.add_argument(
        "--map",
        type=Path,
        metavar="PATH",
        help="highway_map.csv of the track the simulator drives (default: the generated track)",
    )
    parser.add_argument(
        "--policy",
        default=None,
        metavar="NAME",
        help=(
            "decision policy: keep-lane, rule-based, random, dqn, rule-based-dqn, "
            "package.module:Name (your act(scene) -> Action) or sb3:PATH.zip "
            f"(default {DEFAULT_POLICY}, with the shipped model)"
        ),
    )
    parser.add_argument(
        "--model",
        type=Path,
        metavar="PATH",
        help="trained model file, for the DQN policies (with --train: the weights to start from)",
    )
    parser.add_argument(
        "--max-connections",
        type=positive_int,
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

    parser.add_argument(
        "--no-view",
        action="store_true",
        help="do not serve the live view (the page at / and its websocket /view/ws)",
    )

    parser.add_argument(
        "--view-record",
        type=Path,
        metavar="FILE",
        help="write every frame of the live view to FILE (JSON lines; replay it with "
        "`lanechange view FILE`), whether or not a page is open",
    )

    learn = parser.add_argument_group("online learning (--train)")
    learn.add_argument(
        "--train", action="store_true", help="learn online from the connected simulator"
    )
    learn.add_argument(
        "--out", type=Path, metavar="DIR", help="run folder: checkpoints, metrics.csv, model"
    )
    learn.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    learn.add_argument(
        "--resume", action="store_true", help="continue the run in --out (fresh when empty)"
    )
    learn.add_argument(
        "--max-steps",
        type=positive_int,
        default=None,
        metavar="N",
        help="end an episode after N decisions (smoke runs; default: a whole lap)",
    )
    learn.add_argument(
        "--epsilon-start",
        type=float,
        default=None,
        metavar="E",
        help="exploration at the first decision (default 1.0; 0.1 with --model)",
    )
    learn.add_argument(
        "--learner-priority",
        choices=("idle", "normal"),
        default=None,
        help="CPU priority of the learner process: idle (default; Linux SCHED_IDLE: it learns "
        "on spare CPU only, so gradient steps never delay a frame) or normal (learning keeps "
        "up on a machine with no spare CPU, at some frame latency)",
    )


def _online_learner(args: argparse.Namespace) -> OnlineLearner:
    from agent.checkpoint import CheckpointError
    from agent.online import OnlineConfig, OnlineError, OnlineLearner

    if args.out is None:
        raise CliError("--train needs --out DIR for its checkpoints, metrics and model")
    if args.policy not in (None, TRAIN_POLICY):
        raise CliError(f"--train learns the {TRAIN_POLICY} policy; drop --policy {args.policy}")
    config = OnlineConfig(
        out=args.out,
        seed=args.seed,
        map_path=args.map,
        init_model=args.model,
        resume=args.resume,
        max_steps=args.max_steps,
        epsilon_start=args.epsilon_start,
        torch_threads=1,
        learn_in="process",  # gradient steps and checkpoints off the event loop and its GIL
        learner_priority=args.learner_priority or "idle",
    )
    try:
        return OnlineLearner(config)
    except (OnlineError, CheckpointError) as error:
        raise CliError(str(error).splitlines()[0]) from None
    except (ValueError, OSError) as error:
        raise CliError(str(error).splitlines()[0] if str(error) else repr(error)) from None


def run(args: argparse.Namespace) -> int:
    # Heavy imports here, so `lanechange --help` stays fast.
    from bridge.ops import OpsMonitor
    from bridge.server import BridgeStartError, run_server
    from bridge.settings import BridgeSettings
    from bridge.view import ViewHub

    learning_only = [
        flag
        for flag, value in (
            ("--out", args.out),
            ("--resume", args.resume),
            ("--max-steps", args.max_steps),
            ("--epsilon-start", args.epsilon_start),
            ("--learner-priority", args.learner_priority),
        )
        if value
    ]
    if learning_only and not args.train:
        raise CliError(f"{learning_only[0]} is an option of online learning: add --train")
    if args.view_record and args.no_view:
        raise CliError("--view-record records the live view: drop --no-view")
    extras: list[Any] = []
    if args.train and args.out is not None:
        from lanechange.outputs import check_writable

        check_writable(args.out, "--out")
    learner = None
    if args.train:
        learner = _online_learner(args)
        factory: Any = learner.controller_factory
        extras.append(learner.health)
    else:
        factory = _policy_factory(args)
    record = _open_record(args.view_record) if args.view_record else None
    view = None if args.no_view else ViewHub(record=record)
    if view is not None:
        factory = view.wrap(factory)
    ops = OpsMonitor()
    settings = BridgeSettings(
        host=args.host,
        port=args.port,
        max_connections=args.max_connections,
        allowed_origins=tuple(args.allow_origin or ()),
        uvicorn_log_level="info" if getattr(args, "verbose", False) else "warning",
    )
    from lanechange.healthcheck import announce, warn_if_wildcard
    from lanechange.warmup import warm_kernels

    # Compiled before a simulator connects: a first compile mid-lap would stall a frame.
    log = logging.getLogger("bridge")
    log.info("compiling the planner's kernels (seconds on a first start, then cached)")
    log.info("kernels ready in %.2f s", warm_kernels())
    warn_if_wildcard(args.host)
    announce(args.host, args.port)  # the container's HEALTHCHECK probes this port
    try:
        run_server(settings, ops.wrap(factory), health_extras=[ops.health, *extras], view=view)
    except BridgeStartError as error:
        raise CliError(str(error)) from None
    finally:
        if learner is not None:
            learner.close()  # the queued learning work (an episode's checkpoint) finishes
        if ops.frames:
            ops.summary()
        if record is not None:
            record.close()
    return 0


def _open_record(path: Path) -> Any:
    try:
        return path.open("w", encoding="utf-8")
    except OSError as error:
        raise CliError(f"cannot write {path}: {error.strerror or error}") from None


def _policy_factory(args: argparse.Namespace) -> Any:
    try:
        from lanechange import policies  # the composition of planner (and agent) policies
    except ModuleNotFoundError as error:
        if error.name != "lanechange.policies":
            raise
        raise CliError("no policies are installed (lanechange/policies.py is missing)") from None

    try:
        return policies.make_controller_factory(
            policy=args.policy or DEFAULT_POLICY, map_path=args.map, model_path=args.model
        )
    except CliError:
        raise
    except (ValueError, OSError) as error:
        raise CliError(str(error).splitlines()[0] if str(error) else repr(error)) from None
