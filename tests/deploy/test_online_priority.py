"""The learner process of `serve --train` runs below the server's CPU priority (so a frame
preempts a gradient step on a busy machine), and still learns there."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from agent.dqn import DQNConfig
from agent.online import OnlineConfig, OnlineLearner
from agent.online_child import LEARNER_NICE
from agent.online_process import ProcessLearning
from agent.sim_telemetry import sim_telemetry
from mock_sim.api import MockSim

SMALL_DQN = DQNConfig(learning_starts=8, batch_size=8, replay_capacity=2000)
MAX_NICE = 19

pytestmark = pytest.mark.skipif(not hasattr(os, "getpriority"), reason="POSIX priorities")


def learner_niceness(learner: OnlineLearner) -> int:
    side = learner.learning_side
    assert isinstance(side, ProcessLearning) and side.pid is not None
    side.drain()  # the child has started (and set its priority) once it answers a drain
    return os.getpriority(os.PRIO_PROCESS, side.pid)


def drive(learner: OnlineLearner, frames: int) -> None:
    controller = learner.controller_factory()
    sim = MockSim(None, "udacity", 1)
    for _ in range(frames):
        control = controller.on_telemetry(sim_telemetry(sim))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(10)


def test_the_learner_process_runs_niced_by_default_and_learns(tmp_path: Path) -> None:
    config = OnlineConfig(out=tmp_path / "run", dqn=SMALL_DQN, learn_in="process")
    assert config.learner_nice == LEARNER_NICE > 0
    server_nice = os.getpriority(os.PRIO_PROCESS, 0)
    learner = OnlineLearner(config)
    try:
        assert learner_niceness(learner) == min(server_nice + LEARNER_NICE, MAX_NICE)
        drive(learner, 100)  # 20 simulated seconds: decisions and gradient steps
        learner.learning_side.drain()
        assert learner.learning_side.counters()["updates"] > 0
        assert learner.health()["learning"]["queued"] == 0
    finally:
        learner.close()
    assert os.getpriority(os.PRIO_PROCESS, 0) == server_nice  # the server's own is untouched


def test_learner_nice_0_keeps_the_servers_priority(tmp_path: Path) -> None:
    config = OnlineConfig(out=tmp_path / "run", dqn=SMALL_DQN, learn_in="process", learner_nice=0)
    learner = OnlineLearner(config)
    try:
        assert learner_niceness(learner) == os.getpriority(os.PRIO_PROCESS, 0)
    finally:
        learner.close()
