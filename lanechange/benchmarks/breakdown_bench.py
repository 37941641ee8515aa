"""Where a frame's time goes: a per-frame cost breakdown of a closed-loop in-process lap.

The lap is `agent.rollout.run_lap` itself (rule-based, generated map, udacity traffic, 1 tick
per frame, seed 0), unchanged: timers are wrapped around the call sites from outside, for the
duration of the run only (class attributes and module globals patched, then restored), so the
product code carries no timers. Per frame, each stage's time is summed; the figure gives, per
stage, the median and p99 over the frames in which it ran, the mean per frame over all frames
and its share of the frame.

Stages of the in-process frame (they partition it; `loop_other` is the rest of run_lap's loop):
- held_answer: `MockSim.path_head` and `LaneChangeController.answer_held_frame` (every
  frame: whether the planner holds it, and a held frame's whole answer; agent/rollout.py
  `FrameDriver`);
- telemetry_build: `MockSim.frame_values` (the wire's numbers, no text; `telemetry_direct`
  where a frame needs pydantic), on the frames not held;
- validation: the schema's check and the object (agent/sim_telemetry.py: the compiled check
  and direct build of planner/trusted_telemetry.py, or pydantic for a frame that fails it);
- observe: `LaneChangeController.observe` (sync, scene, lateral speeds, lane-change watch);
- policy: the policy's `act` (decision frames only);
- plan: `LaneChangeController.plan` (decision, safety check, path extension);
- sim_control, sim_tick: `MockSim.apply_control` (`resend_path_left` on a held frame),
  `MockSim.advance`.
Parts of the above (inclusive): scene (`build_scene`, in observe), safety (the safety check's
functions, in observe and plan), speed_profile (in plan: the path's speed profile, with its
points since `extend_block`).
What the bridge adds per frame, timed beside the lap (not part of it): encode (`encode_control`
of the frame's control) and, every 20th frame, the wire reference path the in-process frame
skips: wire_telemetry_build (`MockSim.telemetry`: print and parse) and wire_validation
(`Telemetry.model_validate` of the parsed object).

Run alone: `python -m lanechange.benchmarks.breakdown_bench [--quick]`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

FRAME_STAGES = (
    "held_answer",
    "telemetry_build",
    "validation",
    "observe",
    "policy",
    "plan",
    "sim_control",
    "sim_tick",
)
PART_STAGES = ("scene", "safety", "speed_profile")
BESIDE_STAGES = ("encode", "wire_telemetry_build", "wire_validation")
WIRE_EVERY = 20


class _Recorder:
    """Per-frame sums of each stage's time (ns); a frame starts at each telemetry build."""

    def __init__(self) -> None:
        self.frames: list[dict[str, int]] = []
        self.current: dict[str, int] = {}
        self.frame_started = 0
        self.frame_walls: list[int] = []

    def new_frame(self) -> None:
        now = time.perf_counter_ns()
        if self.frame_started:
            self.frames.append(self.current)
            self.frame_walls.append(now - self.frame_started)
        self.current = {}
        self.frame_started = now

    def add(self, stage: str, ns: int) -> None:
        self.current[stage] = self.current.get(stage, 0) + ns

    def timed(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        clock = time.perf_counter_ns
        add = self.add

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                add(stage, clock() - start)

        return wrapper


@contextmanager
def _patched(patches: list[tuple[Any, str, Any]]) -> Iterator[None]:
    """Set attributes for the duration of the block, then put the originals back."""
    saved = [(owner, name, owner.__dict__[name]) for owner, name, _ in patches]
    try:
        for owner, name, value in patches:
            setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)


def _instrumented_lap(max_sim_s: float) -> tuple[_Recorder, dict[str, Any]]:
    import agent.sim_telemetry as adapter
    import planner.lane_controller as lc
    from agent.rollout import make_controller, run_lap
    from bridge.frames import encode_control
    from mock_sim.api import MockSim
    from planner.messages import Telemetry

    rec = _Recorder()
    clock = time.perf_counter_ns
    frame_no = [0]
    head_of = MockSim.path_head
    wire = MockSim.telemetry

    def path_head(sim: MockSim) -> Any:  # the first call of every frame (FrameDriver.step)
        rec.new_frame()
        frame_no[0] += 1
        if frame_no[0] % WIRE_EVERY == 0:  # the reference path, beside the lap
            start = clock()
            obj = wire(sim)
            rec.add("wire_telemetry_build", clock() - start)
            start = clock()
            Telemetry.model_validate(obj)
            rec.add("wire_validation", clock() - start)
        start = clock()
        out = head_of(sim)
        rec.add("held_answer", clock() - start)
        return out

    controller = make_controller("rule-based", None, 0)
    controller.policy = _TimedPolicy(controller.policy, rec)
    observe, plan = controller.observe, controller.plan
    controller.observe = rec.timed("observe", observe)  # type: ignore[method-assign]
    controller.plan = rec.timed("plan", plan)  # type: ignore[method-assign]
    answer_held = rec.timed("held_answer", controller.answer_held_frame)
    on_telemetry = controller.on_telemetry

    def encoded(control: Any) -> Any:  # the bridge encodes every frame's control
        if control is not None:
            start = clock()
            encode_control(control)
            rec.add("encode", clock() - start)
        return control

    def held_frame(n_prev: int, x: float, y: float) -> Any:
        return encoded(answer_held(n_prev, x, y))

    def whole_frame(telemetry: Any) -> Any:
        return encoded(on_telemetry(telemetry))

    controller.answer_held_frame = held_frame  # type: ignore[method-assign]
    controller.on_telemetry = whole_frame  # type: ignore[method-assign]
    patches: list[tuple[Any, str, Any]] = [
        (MockSim, "path_head", path_head),
        (MockSim, "frame_values", rec.timed("telemetry_build", MockSim.frame_values)),
        (MockSim, "telemetry_direct", rec.timed("telemetry_build", MockSim.telemetry_direct)),
        (MockSim, "apply_control", rec.timed("sim_control", MockSim.apply_control)),
        (MockSim, "resend_path_left", rec.timed("sim_control", MockSim.resend_path_left)),
        (MockSim, "advance", rec.timed("sim_tick", MockSim.advance)),
        (adapter, "from_columns", rec.timed("validation", adapter.from_columns)),
        (adapter, "validate", rec.timed("validation", adapter.validate)),
    ]
    # The planner's inner call sites, where they exist (names may move as the planner changes).
    for name, stage in (
        ("build_scene", "scene"),
        ("check_lane_change", "safety"),
        ("predict_ego", "safety"),
        ("cars_to_check", "safety"),
        ("assess", "safety"),
        ("speed_profile", "speed_profile"),
        # The path's speed profile and block in one compiled call (planner/extend_kernel.py).
        ("extend_block", "speed_profile"),
    ):
        if name in lc.__dict__:
            patches.append((lc, name, rec.timed(stage, lc.__dict__[name])))
    with _patched(patches):
        lap = run_lap(controller, None, "udacity", 0, ticks_per_cycle=1, max_sim_s=max_sim_s)
    rec.new_frame()  # close the last frame
    return rec, lap


class _TimedPolicy:
    """A policy wrapper that times `act`."""

    def __init__(self, inner: Any, rec: _Recorder) -> None:
        self.inner = inner
        self.rec = rec

    def act(self, scene: Any) -> Any:
        start = time.perf_counter_ns()
        try:
            return self.inner.act(scene)
        finally:
            self.rec.add("policy", time.perf_counter_ns() - start)


def _stage_figures(values_ns: list[int], frames: int, frame_mean_ns: float) -> dict[str, Any]:
    if not values_ns:
        return {"p50_ms": None, "p99_ms": None, "frames": 0}
    arr = np.array(values_ns, dtype=np.float64) / 1e6
    mean_per_frame = float(arr.sum()) / frames
    return {
        "p50_ms": round(float(np.percentile(arr, 50)), 4),
        "p99_ms": round(float(np.percentile(arr, 99)), 4),
        "mean_per_frame_ms": round(mean_per_frame, 4),
        "share": round(mean_per_frame * 1e6 / frame_mean_ns, 3) if frame_mean_ns else None,
        "frames": len(values_ns),
    }


def breakdown(max_sim_s: float, skip_frames: int = 50) -> dict[str, Any]:
    """The instrumented lap's figures (the first `skip_frames` frames are warm-up)."""
    rec, lap = _instrumented_lap(max_sim_s)
    frames = rec.frames[skip_frames:]
    walls = rec.frame_walls[skip_frames:]
    n = len(frames)
    wall = np.array(walls, dtype=np.float64)
    beside = np.array([sum(f.get(s, 0) for s in BESIDE_STAGES) for f in frames], dtype=np.float64)
    frame_ns = wall - beside  # the in-process frame itself
    frame_mean = float(frame_ns.mean()) if n else 0.0
    out: dict[str, Any] = {}
    for stage in (*FRAME_STAGES, *PART_STAGES, *BESIDE_STAGES):
        values = [f[stage] for f in frames if stage in f]
        out[stage] = _stage_figures(values, n, frame_mean)
    rest = [
        int(t - sum(f.get(s, 0) for s in FRAME_STAGES))
        for f, t in zip(frames, frame_ns, strict=True)
    ]
    out["loop_other"] = _stage_figures(rest, n, frame_mean)
    frame_ms = frame_ns / 1e6
    return {
        "stages": out,
        "frame_ms": {
            "p50": round(float(np.percentile(frame_ms, 50)), 4),
            "p99": round(float(np.percentile(frame_ms, 99)), 4),
            "mean": round(float(frame_ms.mean()), 4),
        },
        "frames": n,
        "sim_time_s": round(float(lap["sim_time_s"]), 1),
        "setting": "rule-based, generated map, udacity traffic, 1 tick per frame, seed 0",
    }


def run(quick: bool) -> dict[str, Any]:
    return {"frame_breakdown": breakdown(max_sim_s=30.0 if quick else 120.0)}


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
