"""Online learning in the worker thread (`learn_in="thread"`): frames never wait on a gradient
step, and nothing submitted is lost or reordered."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import torch

from agent.dqn import DQNConfig
from agent.online import OnlineConfig, OnlineLearner
from agent.sim_telemetry import sim_telemetry
from mock_sim.api import MockSim

SMALL_DQN = DQNConfig(learning_starts=8, batch_size=8, replay_capacity=2000)


def drive(controller: Any, sim: MockSim, frames: int, ticks: int = 10) -> None:
    for _ in range(frames):
        control = controller.on_telemetry(sim_telemetry(sim))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks)


def test_decisions_go_on_while_a_gradient_step_is_stuck(tmp_path: Path) -> None:
    learner = OnlineLearner(OnlineConfig(out=tmp_path, dqn=SMALL_DQN, learn_in="thread"))
    entered, release = threading.Event(), threading.Event()
    update = learner.dqn.update

    def stuck(batch: Any) -> float | None:  # the worker's gradient step, held until released
        entered.set()
        release.wait(60)
        return update(batch)

    learner.dqn.update = stuck  # type: ignore[method-assign]
    controller = learner.controller_factory()
    sim = MockSim(None, "udacity", 4)
    for _ in range(200):
        drive(controller, sim, 5)
        if entered.is_set():
            break
    assert entered.is_set(), "learning never started"
    decisions = controller.inner.stats.decisions
    drive(controller, sim, 100)  # 20 s more with the gradient step still stuck
    assert not release.is_set()
    assert controller.inner.stats.decisions >= decisions + 5
    assert learner.learning_side.queue_size() >= 5  # the transitions wait, the frames do not
    release.set()
    learner.close()
    assert learner.dqn.steps == learner.steps == len(learner.replay)
    assert learner.dqn.updates >= 5 and learner.health()["learning"]["errors"] == {}


def test_acting_uses_a_copy_refreshed_from_the_learner(tmp_path: Path) -> None:
    learner = OnlineLearner(OnlineConfig(out=tmp_path, dqn=SMALL_DQN, learn_in="thread"))
    acting = learner.learning_side.acting.online
    assert acting is not learner.dqn.online
    drive(learner.controller_factory(), MockSim(None, "udacity", 2), 150)
    learner.learning_side.drain()
    assert learner.dqn.updates > 0
    learner.learning_side.refresh()  # what the next decision does first
    for name, value in learner.dqn.online.state_dict().items():
        assert torch.equal(acting.state_dict()[name], value), name
    health = learner.health()["learning"]
    assert health["mode"] == "thread" and health["update_ms_p50"] is not None
    learner.close()
