"""`lanechange bench`: run every benchmark and print one JSON object of figures."""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
from pathlib import Path

HELP = "measure speed figures (bridge latency, sim speed, planner latency, training) as JSON"
DESCRIPTION = """\
Run the project's benchmarks and print their figures as one JSON object.

Figures are medians and percentiles over repeated runs on this machine; compare ratios, not
absolute times, across machines. Each package contributes one module in
lanechange/benchmarks/.
"""

# Module name in lanechange.benchmarks -> what it measures.
BENCHMARKS = (
    "bridge_bench",
    "sim_bench",
    "planner_bench",
    "train_bench",
    "breakdown_bench",
    "serve_train_bench",
    "serve_breakdown_bench",
    "view_bench",
    "ray_bench",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--only", action="append", choices=BENCHMARKS, help="run only this benchmark (repeatable)"
    )
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run)")
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the figures here")


def run(args: argparse.Namespace) -> int:
    figures: dict[str, object] = {
        "machine": {
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
        },
    }
    for name in args.only or BENCHMARKS:
        module = importlib.import_module(f"lanechange.benchmarks.{name}")
        print(f"bench: running {name} ...", file=sys.stderr, flush=True)
        figures.update(module.run(quick=args.quick))
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0
