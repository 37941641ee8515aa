"""With a worker (thread or learner process), a frame's transition reaches the learning side
after the frame's decision is made (so waking the worker does not compete with the decision's
own torch calls); inline it is stored first, so the action sees the update, as in training."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from agent.dqn import DQNConfig
from agent.online import OnlineConfig, OnlineLearner
from agent.sim_telemetry import sim_telemetry
from mock_sim.api import MockSim

SMALL_DQN = DQNConfig(learning_starts=8, batch_size=8, replay_capacity=2000)


def record_calls(learner: OnlineLearner) -> list[str]:
    """The learning side's submit / end_episode / refresh calls, in order (refresh: the
    decision's acting step)."""
    calls: list[str] = []
    side: Any = learner.learning_side
    for name in ("submit", "end_episode", "refresh"):
        original = getattr(side, name)

        def wrapped(*args: Any, _name: str = name, _original: Any = original) -> Any:
            calls.append(_name)
            return _original(*args)

        setattr(side, name, wrapped)
    return calls


def drive(learner: OnlineLearner, frames: int) -> list[list[str]]:
    """Per frame, the calls it made."""
    calls = record_calls(learner)
    controller = learner.controller_factory()
    sim = MockSim(None, "udacity", 3)
    per_frame = []
    for _ in range(frames):
        calls.clear()
        control = controller.on_telemetry(sim_telemetry(sim))
        per_frame.append(list(calls))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(10)
    return per_frame


@pytest.mark.parametrize("learn_in", ["thread", "process"])
def test_a_worker_gets_the_transition_after_the_decision(tmp_path: Path, learn_in: str) -> None:
    config = OnlineConfig(out=tmp_path, dqn=SMALL_DQN, learn_in=learn_in, max_steps=5)  # type: ignore[arg-type]
    learner = OnlineLearner(config)
    try:
        frames = drive(learner, 120)
        decided = [calls for calls in frames if "submit" in calls and "refresh" in calls]
        assert len(decided) >= 10
        # The decision (refresh) first, then what it closed, in order.
        assert all(
            calls == ["refresh", "submit"] or calls == ["refresh", "submit", "end_episode"]
            for calls in decided
        )
        ends = [calls for calls in frames if "end_episode" in calls]
        assert ends and all(calls.index("submit") < calls.index("end_episode") for calls in ends)
        learner.learning_side.drain()
        assert learner.learning_side.queue_size() == 0
        assert learner.learning_side.counters()["steps"] == learner.steps
    finally:
        learner.close()
    assert len(learner.rows) == learner.episodes_ended >= 1


def test_inline_stores_the_transition_before_the_decision(tmp_path: Path) -> None:
    learner = OnlineLearner(OnlineConfig(out=tmp_path, dqn=SMALL_DQN, learn_in="inline"))
    frames = drive(learner, 120)
    decided = [calls for calls in frames if "submit" in calls and "refresh" in calls]
    assert len(decided) >= 5
    assert all(calls.index("submit") < calls.index("refresh") for calls in decided)
    learner.close()
