"""`lanechange sweep`: a grid of training configs x seeds, trained and evaluated on Ray."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "train and evaluate a grid of configs x seeds as Ray tasks; a leaderboard"
DESCRIPTION = """\
Run a sweep (needs `pip install 'lanechange[ray]'`): every cell, one training config and one run
seed, is a Ray task that trains (as `lanechange train`) and then evaluates the model on held-out
evaluation seeds (as `lanechange evaluate`). Finished cells are kept under OUT/cells/ and are
not rerun, so an interrupted sweep continues where it stopped. At the end:
OUT/leaderboard.md, OUT/leaderboard.json and OUT/leaderboard.png, best config first (safety
rate, then average speed, over all its seeds' evaluation laps).

The file: [sweep] (seeds, episodes, eval_episodes, eval_seed, eval_policy,
eval_ticks_per_cycle, traffic, map), [base] and [grid] ("dqn.<field>" / "env.<field>" keys;
the grid's lists multiply). examples/sweep-tiny.toml is a working one.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE.toml", help="the sweep file")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="sweep folder (default: runs/sweep/<FILE's name>)",
    )
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="Ray address: 'auto' or ray://HOST:PORT (default: a local Ray on this machine)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import logging
    import sys

    from agent.distributed.sweep_spec import SweepError, load_spec
    from lanechange.errors import CliError
    from lanechange.outputs import check_writable
    from lanechange.ray_cli import connect_or_fail, ray_address

    try:
        spec = load_spec(args.file)
    except SweepError as error:
        raise CliError(str(error)) from None
    out = args.out or Path("runs/sweep") / args.file.stem
    check_writable(out, "--out")
    if not getattr(args, "verbose", False):
        logging.getLogger("planner").setLevel(logging.WARNING)
    from agent.distributed.sweep import finished, run_sweep

    todo = sum(1 for cell in spec.cells if finished(out, cell) is None)
    print(
        f"sweep: {len(spec.cells)} cells ({len(spec.cells) - todo} finished before), out {out}",
        file=sys.stderr,
        flush=True,
    )
    if todo:
        connect_or_fail(args.ray)
    summary = run_sweep(spec, out, ray_address(args.ray), progress=not args.no_progress)
    from agent.distributed.sweep_spec import markdown

    print(markdown(summary["leaderboard"]))
    print(
        f"sweep: ran {summary['ran']}, skipped {summary['skipped']} finished, "
        f"{len(summary['failed'])} failed; wrote {', '.join(map(str, summary['files']))}"
    )
    return 1 if summary["failed"] else 0
