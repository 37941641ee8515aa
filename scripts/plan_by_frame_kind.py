"""plan_ms by kind of frame: lane keeping, mid-change, and frames that run a safety assessment.

    PYTHONPATH=$PWD python scripts/plan_by_frame_kind.py [FRAMES]

Drives the rule-based policy over the mock simulator in-process (generated track, udacity
traffic, seed 0, 1 tick per frame) and times `Telemetry.model_validate` + `on_telemetry` of
every frame, as `lanechange bench`'s planner_bench does; then prints p50/p90/p99 per kind. A
frame's kind: it ran `_assess` (a change asked or re-checked), it was in a change without one,
or it kept its lane. The first 50 frames (the start) are left out.
"""

from __future__ import annotations

import sys
import time

import numpy as np

import planner.lane_controller as lc
from agent.rollout import make_controller
from mock_sim.api import MockSim
from planner.messages import Telemetry


def main(frames: int) -> None:
    calls = {"assess": 0}
    original = lc.LaneChangeController._assess

    def counted(self: lc.LaneChangeController, *args: object, **kwargs: object) -> object:
        calls["assess"] += 1
        return original(self, *args, **kwargs)

    lc.LaneChangeController._assess = counted
    sim = MockSim(None, "udacity", 0)
    sim.reset(0)
    controller = make_controller("rule-based", None, 0)
    rows = []
    for _ in range(frames):
        obj = sim.telemetry()
        before, active = calls["assess"], controller.lane_change_active
        start = time.perf_counter_ns()
        control = controller.on_telemetry(Telemetry.model_validate(obj))
        ms = (time.perf_counter_ns() - start) / 1e6
        rows.append((ms, calls["assess"] - before, active or controller.lane_change_active))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(1)
    rows = rows[50:]
    t = np.array([r[0] for r in rows])
    assessed = np.array([r[1] for r in rows]) > 0
    changing = np.array([r[2] for r in rows])
    print(f"all p50 {np.percentile(t, 50):.3f} p99 {np.percentile(t, 99):.3f} n {len(t)}")
    kinds = (
        ("with an assessment", assessed),
        ("change, no assessment", changing & ~assessed),
        ("lane keeping", ~changing & ~assessed),
    )
    for name, mask in kinds:
        if mask.any():
            p50, p90, p99 = np.percentile(t[mask], (50, 90, 99))
            share = mask.mean()
            head = f"{name:22s} n {mask.sum():5d} share {share:.3f}"
            print(f"{head} p50 {p50:.3f} p90 {p90:.3f} p99 {p99:.3f} ms")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 15000)
