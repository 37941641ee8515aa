"""A held frame answered from the path's head alone gives the controls the whole frame gives.

`agent.rollout.FrameDriver` asks `LaneChangeController.answer_held_frame` first, with
`MockSim.path_head` (previous_path's length and first point, held equal to the wire's in
tests/mock_sim/test_telemetry_direct.py), builds the telemetry only when the planner does not
hold the frame, and answers a held frame with `MockSim.resend_path_left` (held equal to
`apply_control` in tests/mock_sim/test_resend_path_left.py). Closed-loop laps driven both ways
must answer the same controls, bit for bit, frame for frame, with the same counters of the
controller and of the lap, while the head alone answers most frames at 1 tick a frame.
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from agent.rollout import FrameDriver, make_controller
from mock_sim.api import MockSim
from planner.lane_controller import MAP_CHECK_EVERY
from planner.messages import Control

LAP_TICKS = 3000  # 60 s of each lap


def _drive(
    policy: str, map_path: Path | None, traffic: str, seed: int, ticks: int, lean: bool
) -> tuple[list[bytes], str, list[int]]:
    """Every frame's control as bytes, the counters of the controller and of the lap, and
    the frames (numbered by the controller's count before each) that the path's head alone
    answered."""
    controller = make_controller(policy, map_path, seed)
    sim = MockSim(map_path, traffic, seed)
    sim.reset(seed)
    from_head: list[int] = []
    answer_held = controller.answer_held_frame

    def recorded(n_prev: int, x: float, y: float) -> Control | None:
        frames_before = controller.stats.frames
        control = answer_held(n_prev, x, y)
        if control is not None:
            from_head.append(frames_before)
        return control

    controller.answer_held_frame = recorded  # type: ignore[method-assign]
    step = FrameDriver(controller, sim, full_frames=not lean).step
    controls: list[bytes] = []
    while not sim.lap_completed and sim.ticks < LAP_TICKS:
        control = step(ticks)
        n = len(control.next_x)
        controls.append(struct.pack(f"<i{n}d{n}d", n, *control.next_x, *control.next_y))
    counters = f"{controller.stats!r} {sim.lap_summary()!r} {sim.monitor_values()!r}"
    return controls, counters, from_head


def _assert_same_laps(
    policy: str, map_path: Path | None, traffic: str, seed: int, ticks: int
) -> list[int]:
    full, full_stats, none = _drive(policy, map_path, traffic, seed, ticks, lean=False)
    lean, lean_stats, from_head = _drive(policy, map_path, traffic, seed, ticks, lean=True)
    assert not none
    assert len(lean) == len(full)
    first = next((i for i, (a, b) in enumerate(zip(full, lean, strict=True)) if a != b), None)
    assert first is None, f"frame {first} differs"
    assert lean_stats == full_stats
    # The map check's frames are never answered from the head (it needs the pose).
    assert all(frame % MAP_CHECK_EVERY for frame in from_head)
    return from_head


@pytest.mark.parametrize(
    ("policy", "traffic", "seed"),
    [("rule-based", "udacity", 0), ("rule-based", "dense", 1), ("random", "dense", 2)],
)
def test_head_answers_equal_whole_frames_on_the_generated_map(
    policy: str, traffic: str, seed: int
) -> None:
    from_head = _assert_same_laps(policy, None, traffic, seed, ticks=1)
    # Two frames in three are held when lane keeping; the head answers all but the map
    # check's (one in ten): 0.6 of a lap's frames.
    assert len(from_head) > 0.5 * LAP_TICKS


@pytest.mark.parametrize(
    ("policy", "traffic"), [("rule-based", "udacity"), ("adversarial", "dense")]
)
def test_head_answers_equal_whole_frames_on_the_real_map(
    real_map_path: Path, policy: str, traffic: str
) -> None:
    from_head = _assert_same_laps(policy, real_map_path, traffic, 3, ticks=1)
    assert len(from_head) > 0.5 * LAP_TICKS


def test_at_three_ticks_a_frame_nothing_is_held_and_nothing_changes() -> None:
    assert _assert_same_laps("rule-based", None, "udacity", 0, ticks=3) == []
