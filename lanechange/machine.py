"""What `lanechange bench` ran on: enough to tell two machines apart and to scale between them.

The figures of one tree moved by 1.4-1.6x between two sessions of the same "2-core machine"
(round twelve, README *Speed*): the host's CPU had changed. So every bench now records the CPU
model, numpy's SIMD level and `python_loop_ms`, a fixed plain-Python workload. The ratio of two
machines' `python_loop_ms` is a first, rough scale between their figures.

A shared host can also change speed within one run: round fourteen's host read 11-13 ms and
18-24 ms a few seconds apart. So the bench samples `python_loop_ms` again after every
benchmark, and `host_speed` says how far the samples spread; figures from an unsteady run are
not comparable with a steady run's.
"""

from __future__ import annotations

import importlib
import math
import os
import platform
import statistics
import time
from pathlib import Path

CALIBRATION_LOOPS = 50_000  # about 12 ms of plain Python on the AMD EPYC 2-core machine
CALIBRATION_REPEATS = 7
# Samples of one run further apart than this ratio (slowest over fastest) mark the host as
# unsteady: the same tree's figures moved by about that much between two such spells.
STEADY_RATIO = 1.25


def cpu_model_from_cpuinfo(text: str) -> str | None:
    """The first `model name` of a /proc/cpuinfo text (None without one)."""
    for line in text.splitlines():
        name, sep, value = line.partition(":")
        if sep and name.strip() == "model name" and value.strip():
            return value.strip()
    return None


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name where the system says it, else what `platform` knows."""
    try:
        model = cpu_model_from_cpuinfo(cpuinfo.read_text(errors="replace"))
    except OSError:
        model = None
    return model or platform.processor() or platform.machine() or "unknown"


def numpy_simd() -> list[str]:
    """numpy's SIMD levels in use: its baseline, then each dispatch target this CPU has (and
    NPY_DISABLE_CPU_FEATURES leaves on); empty where numpy does not say."""
    try:
        umath = importlib.import_module("numpy._core._multiarray_umath")
    except ImportError:
        return []
    features = getattr(umath, "__cpu_features__", {})
    baseline = list(getattr(umath, "__cpu_baseline__", []))
    dispatch = [name for name in getattr(umath, "__cpu_dispatch__", []) if features.get(name)]
    return baseline + dispatch


def _calibration_work(loops: int) -> float:
    # Float maths, calls, tuples and a list, as the planner's and the simulator's Python does.
    total = 0.0
    recent: list[tuple[float, int]] = []
    for i in range(loops):
        x = math.hypot(i * 0.5, 3.0) + (i % 7) * 0.25
        recent.append((x, i))
        if len(recent) > 64:
            recent.clear()
        total += x
    return total


def python_loop_ms(loops: int = CALIBRATION_LOOPS, repeats: int = CALIBRATION_REPEATS) -> float:
    """Median wall time of the fixed plain-Python workload, in ms."""
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        _calibration_work(loops)
        samples.append((time.perf_counter() - start) * 1e3)
    return round(statistics.median(samples), 3)


def machine_info() -> dict[str, object]:
    """The bench's `machine` block."""
    return {
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_model": cpu_model(),
        "logical_cpus": os.cpu_count(),
        "numpy_simd": numpy_simd(),
        "python_loop_ms": python_loop_ms(),
    }


def host_speed(samples_ms: list[float], steady_ratio: float = STEADY_RATIO) -> dict[str, object]:
    """The bench's `host_speed` block from its `python_loop_ms` samples (one before the run and
    one after each benchmark): the samples, their spread (slowest over fastest) and whether
    the host stayed steady within `steady_ratio`."""
    if not samples_ms or min(samples_ms) <= 0.0:
        raise ValueError("host_speed needs positive python_loop_ms samples")
    ratio = max(samples_ms) / min(samples_ms)
    return {
        "python_loop_ms": [round(v, 3) for v in samples_ms],
        "slowest_over_fastest": round(ratio, 3),
        "steady": ratio <= steady_ratio,
    }


def unsteady_warning(block: dict[str, object]) -> str | None:
    """One line for stderr when `host_speed` found the host unsteady, else None."""
    if block["steady"]:
        return None
    samples = block["python_loop_ms"]
    assert isinstance(samples, list)
    return (
        f"bench: this machine's speed changed during the run (python_loop_ms "
        f"{min(samples):.1f} to {max(samples):.1f} ms, {block['slowest_over_fastest']}x): "
        "compare these figures only with runs of the same spell, or run two trees alternately"
    )
