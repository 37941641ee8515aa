"""`lanechange evaluate`: the paper's Table II on evaluation seeds, with 95% intervals."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "compare policies as in the paper's Table II (speed, lane changes, safety rate)"
DESCRIPTION = """\
Drive N in-process laps of the mock simulator per policy, every policy on the same traffic
seeds, and report the paper's Table II: average speed (MPH), lane changes per lap and safety
rate (share of laps without a collision), plus the simulator's monitor incidents and the safety
check's vetoes and aborts, each mean with a 95% interval (Student t; Wilson for the safety
rate), and the check's cost: rule-based-dqn's speed lost against dqn (the same network
unchecked), when both run. `adversarial` (a test opponent: always asks for the change that
brings the ego closest to a car) can be run beside `random`.

Seeds: lap j of --seed E uses simulator seed 1000000 + 1000*E + j; training uses seeds below
1000000, so no evaluation lap repeats a training lap's traffic.
Writes --json (all figures and every lap), a Markdown table beside it (.md) and a chart (.png).

--ray [ADDRESS]: run the laps as Ray tasks (needs `pip install 'lanechange[ray]'`): no address
starts a local Ray on this machine's CPUs; `auto` or `ray://HOST:PORT` joins a cluster. The
figures are the local run's (same laps, same JSON apart from wall times).
"""

POLICY_CHOICES = (
    "keep-lane",
    "random",
    "adversarial",
    "rule-based",
    "dqn",
    "rule-based-dqn",
    "paper-rule-based-dqn",  # the shipped model of `train --preset paper`, for the paper's row
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--policies",
        default="random,rule-based,dqn,rule-based-dqn",
        help="comma-separated policies (default: random,rule-based,dqn,rule-based-dqn); "
        "paper-rule-based-dqn is the shipped model of `train --preset paper`; also "
        "package.module:Name (a class or object with act(scene) -> Action) or sb3:PATH.zip, "
        "both behind the safety check",
    )
    parser.add_argument("--episodes", type=int, default=10, help="laps per policy (default: 10)")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed, 0..999 (default: 0)")
    parser.add_argument("--traffic", default="udacity", help="traffic model (default: udacity)")
    parser.add_argument(
        "--map", type=Path, default=None, help="highway_map.csv (default: generated track)"
    )
    parser.add_argument(
        "--model", type=Path, default=None, help="DQN weights (default: the shipped model)"
    )
    parser.add_argument(
        "--ticks-per-cycle",
        type=int,
        default=3,
        help="physics ticks per telemetry frame (default: 3; 1 is lockstep, 3x slower)",
    )
    parser.add_argument(
        "--json",
        type=Path,
        default=Path("runs/evaluate/table2.json"),
        help="where to write the results (default: runs/evaluate/table2.json)",
    )
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="run the laps as Ray tasks: no ADDRESS (or 'local') on this machine, "
        "'auto' or ray://HOST:PORT on a cluster",
    )


def run(args: argparse.Namespace) -> int:
    import logging
    import sys

    from agent.dqn import configure_threads
    from agent.evaluate import evaluate, make_lap_runner, markdown_table
    from agent.model_io import ModelError
    from agent.plots import plot_evaluation
    from lanechange.errors import CliError
    from planner.errors import MapError

    names = [n.strip() for n in args.policies.split(",") if n.strip()]
    unknown = [n for n in names if n not in POLICY_CHOICES and ":" not in n]
    if not names or unknown:
        raise CliError(
            f"unknown policy {unknown[0] if unknown else '(none)'}; "
            f"choose from {', '.join(POLICY_CHOICES)}"
        )
    if not 1 <= args.episodes <= 1000:
        raise CliError("--episodes must be between 1 and 1000")
    if not 0 <= args.seed < 1000:
        raise CliError("--seed must be between 0 and 999")
    if args.ticks_per_cycle < 1:
        raise CliError("--ticks-per-cycle must be at least 1")
    if args.map is not None and not args.map.is_file():
        raise CliError(f"map file {args.map} not found; pass a highway_map.csv or omit --map")
    from mock_sim.traffic import TRAFFIC_PROFILES

    if args.traffic not in TRAFFIC_PROFILES:
        names = ", ".join(sorted(TRAFFIC_PROFILES))
        raise CliError(f"unknown traffic {args.traffic!r}; choose from {names}")
    configure_threads(1)
    if not getattr(args, "verbose", False):
        logging.getLogger("planner").setLevel(logging.WARNING)
    from lanechange.outputs import check_writable
    from lanechange.policies import external_spec

    check_writable(args.json.parent, "--json")
    external = {}
    for name in names:
        if ":" in name:
            spec = external_spec(name)  # CliError in one line for a bad path or class
            external[name] = (lambda spec=spec: spec.build(None, 0), spec.safety_check)
    if args.ray is None:
        runner = make_lap_runner(
            args.map, args.traffic, args.ticks_per_cycle, args.model, external=external
        )
    elif external:
        raise CliError(
            "--ray runs the built-in policies only; drop --ray for " + ", ".join(external)
        )
    else:
        from lanechange.ray_cli import ray_eval_runner

        runner = ray_eval_runner(args, names)

    def progress(name: str, sim_seed: int, lap: dict) -> None:
        print(
            f"evaluate: {name:<15} seed {sim_seed}: {lap['avg_speed_mph']:.2f} MPH, "
            f"{lap['lane_changes']} changes, {lap.get('vetoes', 0)} vetoes, "
            f"{lap.get('aborts', 0)} aborts, {lap['collisions']} collisions",
            file=sys.stderr,
            flush=True,
        )

    try:
        result = evaluate(names, args.episodes, args.seed, runner, on_lap=progress)
    except ModelError as error:
        raise CliError(f"{error}; pass --model PATH to a model from `lanechange train`") from error
    except MapError as error:
        raise CliError(str(error)) from error
    result["settings"] = {
        "episodes": args.episodes,
        "seed": args.seed,
        "traffic": args.traffic,
        "map": str(args.map) if args.map else "generated",
        "model": str(args.model) if args.model else "shipped",
        "ticks_per_cycle": args.ticks_per_cycle,
    }
    table = markdown_table(result["policies"])
    print(table)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    args.json.with_suffix(".md").write_text(table + "\n")
    chart = plot_evaluation(result["policies"], args.json.with_suffix(".png"))
    print(f"evaluate: wrote {args.json}, {args.json.with_suffix('.md')} and {chart}")
    return 0
