"""`lanechange train`: train the paper's rule-based DQN on the mock simulator, in-process."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

HELP = "train the rule-based DQN on the mock simulator (checkpoints, metrics CSV, Fig. 5 PNG)"
DESCRIPTION = """\
Train the paper's DQN lane-change policy on the headless mock simulator, in-process: one episode
is one lap, one step one decision period, with the planner's controller and (by default) the
rule-based safety check between the network and the road, as in the paper's rule-based DQN.

Writes into --out: checkpoints/ (one per episode, atomic; --resume continues from the last),
metrics.csv (one row per episode), model.safetensors + model.json (the greedy policy's weights
and their sha256; pass it to serve/evaluate with --model) and training.png (mean speed and lane
changes per episode, like the paper's Fig. 5).

Presets (--preset): "paper" reproduces the paper's setup (state, reward, network, split replay,
epsilon schedule, 100 laps); "default" (the default) adds the levers that paid in our ablation
(see the README's Learning section). Flags override single fields of the preset.

Simulator seeds for training are 1000*SEED + episode, kept apart from evaluation's.

--actors N [--ray ADDRESS]: Ape-X style on Ray (needs `pip install 'lanechange[ray]'`): N rollout
actors drive laps with a recent copy of the network, each at its own exploration rate, and this
process learns, keeping the replay, checkpoints, metrics and figure as above. Without --ray a
local Ray on this machine's CPUs; `auto` or ray://HOST:PORT joins a cluster. Without --actors
training is one loop (bit-reproducible on CPU) whose gradient steps run, by default, in one
child learner process beside the env steps (--learner).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--preset",
        default="default",
        help="named training config: paper (the paper's setup, 100 laps) or default "
        "(default: default)",
    )
    parser.add_argument(
        "--episodes", type=int, default=None, help="laps to train (default: the preset's)"
    )
    parser.add_argument(
        "--double",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Double DQN targets (default: the preset's)",
    )
    parser.add_argument(
        "--dueling",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="dueling Q head (default: the preset's)",
    )
    parser.add_argument(
        "--n-step", type=int, default=None, help="n-step returns (default: the preset's)"
    )
    parser.add_argument(
        "--gamma",
        type=float,
        default=None,
        help="discount per decision (about 1 s); the preset's is 0.95 (a horizon of about 20 s)",
    )
    parser.add_argument(
        "--state",
        choices=("paper", "lookahead"),
        default=None,
        help="paper: 45x3 grid + 3-vector; lookahead: + lane flow to 200 m (default: preset's)",
    )
    parser.add_argument("--seed", type=int, default=0, help="run seed, 0..999 (default: 0)")
    parser.add_argument(
        "--map", type=Path, default=None, help="highway_map.csv (default: generated track)"
    )
    parser.add_argument(
        "--traffic",
        default="udacity",
        help="traffic profile (default: udacity), or a curriculum that cycles profiles lap by "
        "lap: udacity,dense",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("runs/train"), help="run folder (default: runs/train)"
    )
    parser.add_argument("--resume", action="store_true", help="continue the run in --out")
    parser.add_argument(
        "--device", choices=("cpu", "cuda"), default="cpu", help="torch device (default: cpu)"
    )
    parser.add_argument(
        "--learner",
        choices=("auto", "process", "inline", "sequential"),
        default="auto",
        help="who takes the gradient steps: process (a child process, beside each env step: "
        "the env is pure Python and holds the GIL, so only a process uses the second core), "
        "inline (the same schedule and bits in this process), sequential (round nine's "
        "schedule: each decision acts on the newest update; slower); auto: process on CPU, "
        "inline on CUDA (default: auto)",
    )
    parser.add_argument(
        "--ticks-per-cycle",
        type=int,
        default=None,
        help="physics ticks per telemetry frame in training (default: 10)",
    )
    parser.add_argument(
        "--no-safety-check",
        action="store_true",
        help="train without the rule-based constraint (the paper's plain DQN)",
    )
    parser.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="cap decisions per episode (smoke runs; default: a full lap)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--actors",
        type=int,
        default=None,
        metavar="N",
        help="Ape-X training with N rollout actors on Ray (default: single process)",
    )
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="with --actors: Ray address ('auto', ray://HOST:PORT; default a local Ray)",
    )


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from agent.checkpoint import CheckpointError
    from agent.dqn import TrainingDiverged, configure_threads
    from agent.learner import LearnerError
    from agent.presets import preset, with_levers
    from agent.train import TrainError, traffic_names, train
    from lanechange.errors import CliError
    from planner.errors import MapError

    if args.map is not None and not args.map.is_file():
        raise CliError(f"map file {args.map} not found; pass a highway_map.csv or omit --map")
    from mock_sim.traffic import TRAFFIC_PROFILES

    profiles = traffic_names(args.traffic)
    for name in profiles:
        if name not in TRAFFIC_PROFILES:
            names = ", ".join(sorted(TRAFFIC_PROFILES))
            raise CliError(f"unknown traffic {name!r}; choose from {names}")
    if len(profiles) > 1 and args.actors is not None:
        raise CliError("a traffic curriculum (--traffic A,B) trains in one process; drop --actors")
    # The config first: a bad lever is refused before --out is made.
    try:
        base = with_levers(
            preset(args.preset),
            double=args.double,
            dueling=args.dueling,
            n_step=args.n_step,
            state=args.state,
            gamma=args.gamma,
        )
    except ValueError as error:
        raise CliError(str(error)) from None
    from lanechange.outputs import check_writable

    if args.actors is not None and args.learner != "auto":
        raise CliError("--learner applies to the single-process loop; drop it with --actors")
    if args.ray is not None and args.actors is None:
        raise CliError("--ray needs --actors N (the number of rollout actors)")
    check_writable(args.out, "--out")
    configure_threads(1)  # the network is tiny: one thread is fastest and deterministic
    if not getattr(args, "verbose", False):
        # One info line per veto is right for serving, noise under a progress bar.
        logging.getLogger("planner").setLevel(logging.WARNING)
    env = replace(
        base.env,
        map_path=args.map,
        traffic=args.traffic,
        safety_check=not args.no_safety_check,
        max_steps=args.max_steps,
    )
    if args.ticks_per_cycle is not None:
        if args.ticks_per_cycle < 1:
            raise CliError("--ticks-per-cycle must be at least 1")
        env = replace(env, ticks_per_cycle=args.ticks_per_cycle)
    train_args = replace(
        base,
        episodes=args.episodes if args.episodes is not None else base.episodes,
        seed=args.seed,
        out=args.out,
        resume=args.resume,
        device=args.device,
        learner=args.learner,
        env=env,
    )
    try:
        if args.actors is None:
            result = train(train_args, progress=not args.no_progress)
        else:
            from lanechange.ray_cli import ray_train

            result = ray_train(train_args, args)
    except (TrainError, CheckpointError, MapError) as error:
        raise CliError(str(error)) from error
    except LearnerError as error:
        raise CliError(f"{error}; the last good checkpoint in {args.out} is intact") from error
    except TrainingDiverged as error:
        raise CliError(f"{error}; the last good checkpoint in {args.out} is intact") from error
    rows = result.rows
    tail = rows[-10:]
    mph = sum(r["avg_speed_mph"] for r in tail) / len(tail)
    changes = sum(r["lane_changes"] for r in tail) / len(tail)
    print(
        f"train: {result.episodes_done} episodes in {result.wall_s:.1f} s wall; "
        f"last {len(tail)}: {mph:.2f} MPH, {changes:.1f} lane changes per lap"
    )
    print(f"train: model {result.model_path} (+ .json manifest)")
    print(f"train: metrics {args.out / 'metrics.csv'}, figure {result.figure_path}")
    return 0
