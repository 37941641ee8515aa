"""Planner speed: one telemetry frame to one control, and one closed-loop lap in-process.

Figures:
- plan_ms {p50, p99}: `Telemetry.model_validate(obj)` + `controller.on_telemetry` (policy
  rule-based included), timed per frame inside a closed loop with the mock simulator on the
  generated map, udacity traffic, 1 tick per cycle (the mock's own work is not timed);
- closed_loop_lap_s: wall time of one whole lap, `agent.rollout.run_lap`, rule-based,
  ticks_per_cycle 1 (skipped with --quick), and closed_loop_lap_s_k5 the same at 5 ticks per
  cycle (one frame per 0.1 s, what the training env uses). Both include the mock simulator's
  own cost. At 1 tick the planner holds two frames in three, and run_lap answers those from
  the path's head alone, without building their telemetry (agent/rollout.py `FrameDriver`),
  where the websocket lock-step workload builds and parses every frame;
- closed_loop_lap_s_every_frame: the K = 1 lap re-planned on every frame (replan_points 1);
  by default a lane-keeping frame re-plans once 3 points were driven (planner/config.py).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np


def _plan_times_ms(frames: int, seed: int) -> list[float]:
    from agent.rollout import make_controller
    from mock_sim.api import MockSim
    from planner.messages import Telemetry

    sim = MockSim(None, "udacity", seed)
    sim.reset(seed)
    controller = make_controller("rule-based", None, seed)
    times: list[float] = []
    for _ in range(frames):
        obj = sim.telemetry()
        start = time.perf_counter_ns()
        control = controller.on_telemetry(Telemetry.model_validate(obj))
        times.append((time.perf_counter_ns() - start) / 1e6)
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(1)
    return times


def run(quick: bool) -> dict[str, Any]:
    from agent.rollout import make_controller, run_lap
    from planner.config import PlannerConfig

    frames = 2000 if quick else 15000
    times = np.array(_plan_times_ms(frames, seed=0)[50:])  # skip start-up (imports, caches)
    figures: dict[str, Any] = {
        "plan_ms": {
            "p50": round(float(np.percentile(times, 50)), 4),
            "p99": round(float(np.percentile(times, 99)), 4),
            "frames": len(times),
        }
    }
    # Whole laps; --quick skips the K = 1 lap (about 16 000 frames).
    figures["closed_loop_lap"] = {"policy": "rule-based", "map": "generated", "traffic": "udacity"}
    for k, key in ((1, "closed_loop_lap_s"), (5, "closed_loop_lap_s_k5")):
        if quick and k == 1:
            continue
        lap = run_lap("rule-based", None, "udacity", 0, ticks_per_cycle=k)
        figures[key] = round(float(lap["wall_s"]), 3)
        figures["closed_loop_lap"][f"k{k}"] = {
            "completed_lap": bool(lap["completed_lap"]),
            "sim_time_s": round(float(lap["sim_time_s"]), 1),
            "frames": int(lap["frames"]),
        }
    if not quick:
        # The same K = 1 lap without held frames: every frame re-planned (rounds seven to
        # fourteen's default), for comparison with earlier figures.
        every_frame = make_controller("rule-based", None, 0, PlannerConfig(replan_points=1))
        lap = run_lap(every_frame, None, "udacity", 0, ticks_per_cycle=1)
        figures["closed_loop_lap_s_every_frame"] = round(float(lap["wall_s"]), 3)
    return figures
