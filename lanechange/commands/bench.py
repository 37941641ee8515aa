"""`lanechange bench`: run every benchmark and print one JSON object of figures."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from lanechange.arg_types import positive_int
from lanechange.bench_runs import median_figures, spread

HELP = "measure speed figures (bridge latency, sim speed, planner latency, training) as JSON"
DESCRIPTION = """\
Run the project's benchmarks and print their figures as one JSON object.

Figures are medians and percentiles over repeated runs on this machine; compare ratios, not
absolute times, across machines. The 'machine' block says what ran them: the CPU model, numpy's
SIMD level and python_loop_ms, a fixed plain-Python workload (the ratio of two machines'
python_loop_ms is a rough scale between their figures). The 'host_speed' block samples
python_loop_ms again after every benchmark: a shared machine can change speed within a run, and
the bench says so on stderr when it did. Each package contributes one module in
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
    parser.add_argument(
        "--runs",
        type=positive_int,
        default=1,
        metavar="N",
        help="run the benchmarks N times in turn and report each figure's median (the values of "
        "every run under 'runs_values'); 3 is what the README quotes (default: 1)",
    )
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the figures here")


def run(args: argparse.Namespace) -> int:
    from lanechange.machine import host_speed, machine_info, python_loop_ms, unsteady_warning

    machine = machine_info()
    figures: dict[str, object] = {"machine": machine}
    samples = [float(machine["python_loop_ms"])]  # type: ignore[arg-type]
    runs: list[dict[str, object]] = []
    for i in range(args.runs):
        measured: dict[str, object] = {}
        for name in args.only or BENCHMARKS:
            module = importlib.import_module(f"lanechange.benchmarks.{name}")
            of_runs = f" (run {i + 1} of {args.runs})" if args.runs > 1 else ""
            print(f"bench: running {name}{of_runs} ...", file=sys.stderr, flush=True)
            measured.update(module.run(quick=args.quick))
            samples.append(python_loop_ms())
        runs.append(measured)
    if args.runs == 1:
        figures.update(runs[0])
    else:
        figures["runs"] = args.runs
        figures.update(median_figures(runs))
        figures["runs_values"] = spread(runs)
    figures["host_speed"] = speed = host_speed(samples)
    warning = unsteady_warning(speed)
    if warning:
        print(warning, file=sys.stderr)
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0
