"""Compile the numba kernels before a real-time session needs them.

The planner's and the simulator's hot loops are numba kernels, compiled on their first call
(or loaded from numba's cache, a few ms). A kernel first reached mid-lap, at the first lane
change say, would stall that frame for the compile (about half a second a kernel on a cold
cache) while the real simulator drives on. So `lanechange serve` drives a short in-process lap
first, with a policy that changes lanes, and every kernel is ready before a simulator connects.
"""

from __future__ import annotations

import importlib
import logging
import pkgutil
import time
from typing import Any

# The lap that reaches every kernel: the random policy asks for changes from its first
# decisions, and its first 15 s of udacity traffic start, watch and finish several.
WARMUP_POLICY = "random"
WARMUP_SIM_S = 15.0
KERNEL_PACKAGES = ("planner", "mock_sim")


def warm_kernels() -> float:
    """Drive the warm-up lap in-process; returns its wall seconds."""
    from agent.rollout import run_lap

    started = time.perf_counter()
    previous = logging.root.manager.disable
    logging.disable(logging.INFO)  # the warm-up lap's decisions are not the session's
    try:
        run_lap(WARMUP_POLICY, None, "udacity", 0, ticks_per_cycle=1, max_sim_s=WARMUP_SIM_S)
        _reach_rare_kernels()
        _reach_earlier_forms()
    finally:
        logging.disable(previous)
    return time.perf_counter() - started


def _reach_rare_kernels() -> None:
    """The kernels of paths a short lap may not take: a frame with a number beyond the wire's
    exact range (the simulator's printer rule for it), and the exact box test of a car that
    touches the ego."""
    from mock_sim.api import MockSim
    from mock_sim.monitors import car_corners, corners_overlap

    sim = MockSim(None, "udacity", 0)
    sim.world.speed_mps = 1e-9  # prints as 2.236936E-09 mph: outside the exact range
    sim.telemetry_direct()
    box = car_corners(0.0, 0.0, 0.0)
    corners_overlap(box, box)
    _reach_path_kernel()


def _reach_path_kernel() -> None:
    """planner/trajectory.py `extend_path` (its path_kernel): the controller calls it from
    compiled code (planner/extend_kernel.py), which loaded from numba's cache leaves the
    kernel's own entry point uncompiled; other callers call it from Python."""
    import numpy as np

    from agent.rollout import make_controller
    from planner.lateral import LateralPlan
    from planner.sent_path import PointState
    from planner.trajectory import extend_path

    track = make_controller(WARMUP_POLICY).track
    x, y = track.to_xy(np.array([10.0]), np.array([6.0]))
    anchor = PointState(float(x[0]), float(y[0]), 10.0, 6.0, 20.0, 0.0)
    step = np.full(3, 0.4)
    extend_path(
        track, LateralPlan.hold(6.0, 10.0), anchor, np.zeros((6, 0)), step, step, step.cumsum()
    )


def _reach_earlier_forms() -> None:
    """The simulator's kernels that a lap's frames do not call: the control parse with numpy's
    logarithms (parse_and_trim's form where numpy's logarithms are not trusted at the decade
    thresholds, mock_sim.control_parse) and CarFrenet.frenet's kernel (the cars' Frenet on its
    own; mock_sim.frame_kernel computes it inside the frame)."""
    from mock_sim.api import MockSim
    from mock_sim.control_parse import parse_and_trim_with_logs
    from mock_sim.direct_telemetry import DirectTelemetry

    parse_and_trim_with_logs([900.0, 1100.0], 1, 900.0, 1100.0)
    sim = MockSim(None, "udacity", 0)
    tr = sim.world.traffic
    DirectTelemetry(sim.track, sim.config.n_cars).cars.frenet(tr.x, tr.y)


def kernels() -> dict[str, Any]:
    """Every numba kernel (dispatcher) defined in the planner and the simulator, by name."""
    from numba.core.registry import CPUDispatcher

    found: dict[str, Any] = {}
    for package_name in KERNEL_PACKAGES:
        package = importlib.import_module(package_name)
        for info in pkgutil.iter_modules(package.__path__, f"{package_name}."):
            if info.name.endswith("__main__"):
                continue  # a command line, not a library module
            module = importlib.import_module(info.name)
            for name, value in vars(module).items():
                if isinstance(value, CPUDispatcher) and value.__module__ == info.name:
                    found[f"{info.name}.{name}"] = value
    return found


def uncompiled_kernels() -> list[str]:
    """The kernels that no call has compiled (or loaded) in this process yet."""
    return sorted(name for name, kernel in kernels().items() if not kernel.signatures)
