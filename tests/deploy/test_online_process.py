"""Online learning in a learner process (`learn_in="process"`, what `serve --train` uses):
resume across modes, errors and death of the learner process, /healthz, no orphan process.

(That the learner process makes the same transitions and weights as the in-process env is in
tests/agent/test_decision_step.py.)"""

from __future__ import annotations

import json
import logging
import os
import signal
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agent import checkpoint, online_process
from agent.decision_step import Transition
from agent.dqn import DQNConfig
from agent.online import SAMPLE_RNG, OnlineConfig, OnlineError, OnlineLearner
from agent.online_child import lower_priority
from agent.online_process import ProcessLearning
from agent.sim_telemetry import sim_telemetry
from bridge.ops import OpsMonitor
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from mock_sim.api import MockSim
from mock_sim.client import ClientOptions, run_laps

SMALL_DQN = DQNConfig(learning_starts=8, batch_size=8, replay_capacity=2000)
WAIT_S = 60.0  # bound on any wait for the learner process (the CI machine may be loaded)


def config(out: Path, learn_in: str = "process", **overrides: Any) -> OnlineConfig:
    return OnlineConfig(out=out, dqn=SMALL_DQN, learn_in=learn_in, **overrides)  # type: ignore[arg-type]


def drive(controller: Any, sim: MockSim, frames: int, ticks: int = 10) -> None:
    for _ in range(frames):
        control = controller.on_telemetry(sim_telemetry(sim))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks)


def drive_until_episodes(learner: OnlineLearner, sim: MockSim, episodes: int) -> None:
    """Drive until `episodes` episodes ended on the frame side, then wait for their records."""
    controller = learner.controller_factory()
    for _ in range(500):
        if learner.episodes_ended >= episodes:
            break
        drive(controller, sim, 2)
    learner.learning_side.drain()
    assert len(learner.rows) == learner.episodes_ended >= episodes


def process_side(learner: OnlineLearner) -> ProcessLearning:
    side = learner.learning_side
    assert isinstance(side, ProcessLearning)
    return side


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_a_process_checkpoint_resumes_in_thread_mode_and_back(tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = OnlineLearner(config(out, max_steps=6, seed=4))
    pid = process_side(first).pid
    assert pid is not None and pid != os.getpid()
    drive_until_episodes(first, MockSim(None, "udacity", 2), 2)
    first.close()
    assert gone(pid)  # joined: no orphan learner process
    assert [r["episode"] for r in first.rows] == [0, 1]
    found = checkpoint.latest(out / "checkpoints")
    assert found is not None and first.last_checkpoint == found
    saved, saved_replay, state = checkpoint.load(found)
    assert saved.steps == 12 and len(saved_replay) == 12 and saved.updates > 0
    # The learner process's sampling Generator is in the checkpoint, past its seed's start.
    sample_state = state["trainer"][SAMPLE_RNG]
    assert sample_state != np.random.default_rng([4, 1]).bit_generator.state

    thread = OnlineLearner(config(out, "thread", max_steps=6, seed=4, resume=True))
    assert thread.episode.index == 2 and thread.rows == first.rows
    assert thread.dqn.steps == 12 and len(thread.replay) == 12
    assert thread.learning_side.sample_rng.bit_generator.state == sample_state
    for name, value in saved.online.state_dict().items():
        assert torch.equal(thread.dqn.online.state_dict()[name], value), name
    drive_until_episodes(thread, MockSim(None, "udacity", 3), 3)
    thread.close()

    again = OnlineLearner(config(out, max_steps=6, seed=4, resume=True))
    assert again.episode.index == 3 and [r["episode"] for r in again.rows] == [0, 1, 2]
    assert again.learning_side.counters() == {
        "steps": 18,
        "updates": thread.dqn.updates,
        "replay": 18,
    }
    drive_until_episodes(again, MockSim(None, "udacity", 4), 4)
    counters = again.learning_side.counters()
    assert counters["steps"] == counters["replay"] == 24  # the child continued the replay
    assert counters["updates"] > thread.dqn.updates
    again.close()
    resumed, replay, _ = checkpoint.load(again.last_checkpoint)  # type: ignore[arg-type]
    assert resumed.steps == 24 and len(replay) == 24
    assert [r["episode"] for r in again.rows] == [0, 1, 2, 3]


def test_decisions_go_on_while_the_learner_process_is_stopped(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    # SIGSTOP stands for a gradient step that takes for ever (or a learner at idle priority
    # that gets no CPU): the frames must not notice, and one warning says it fell behind.
    monkeypatch.setattr(online_process, "BEHIND_ITEMS", 5)
    learner = OnlineLearner(config(tmp_path / "run", seed=2))
    side = process_side(learner)
    controller = learner.controller_factory()
    sim = MockSim(None, "udacity", 4)
    drive(controller, sim, 60)
    side.drain()
    pid = side.pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    try:
        decisions = controller.inner.stats.decisions
        drive(controller, sim, 100)  # 20 s more with the learner frozen
        assert controller.inner.stats.decisions >= decisions + 10
        assert side.queue_size() >= 10  # the transitions wait, the frames do not
    finally:
        os.kill(pid, signal.SIGCONT)
    behind = [r for r in caplog.records if "items behind" in r.getMessage()]
    assert len(behind) == 1 and behind[0].levelno == logging.WARNING
    assert "--learner-priority normal" in behind[0].getMessage()
    side.drain()
    counters = side.counters()
    assert counters["steps"] == counters["replay"] == learner.steps  # nothing lost
    assert side.queue_size() == 0 and learner.learning and counters["updates"] > 0
    learner.close()
    assert gone(pid)


def bad_transition() -> Transition:
    """A transition the replay refuses (a grid of the wrong size)."""
    obs = {"grid": np.zeros(7, dtype=np.float32), "vector": np.zeros(3, dtype=np.float32)}
    return Transition(obs, 0, 0.0, obs, False)


def test_errors_in_the_learner_process_are_reported_once_and_learning_goes_on(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    learner = OnlineLearner(config(tmp_path / "run", seed=1))
    side = process_side(learner)
    side.submit(bad_transition())
    side.submit(bad_transition())
    drive(learner.controller_factory(), MockSim(None, "udacity", 1), 150)
    side.drain()
    health = learner.health()["learning"]
    assert health["errors"] == {"ValueError": 2} and health["active"]
    assert health["updates"] > 0 and health["update_ms_p50"] is not None
    logged = [r for r in caplog.records if "online learning error (ValueError)" in r.getMessage()]
    assert len(logged) == 1 and "Traceback" in logged[0].getMessage()  # the child's traceback
    learner.close()


def test_when_the_learner_process_dies_the_car_drives_on_greedily(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    learner = OnlineLearner(config(tmp_path / "run", seed=3))
    side = process_side(learner)
    controller = learner.controller_factory()
    sim = MockSim(None, "udacity", 5)
    drive(controller, sim, 100)
    side.drain()
    assert side.counters()["updates"] > 0
    side.refresh()
    weights = {k: v.clone() for k, v in side.acting.online.state_dict().items()}
    pid = side.pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + WAIT_S
    while learner.learning and time.monotonic() < deadline:
        time.sleep(0.05)
    health = learner.health()["learning"]
    assert not health["active"] and "died" in health["stopped"]
    decisions = controller.inner.stats.decisions
    drive(controller, sim, 100)  # 20 s more: the car drives, greedily, with the last weights
    assert controller.inner.stats.decisions >= decisions + 10
    for name, value in side.acting.online.state_dict().items():
        assert torch.equal(value, weights[name]), name
    died = [r for r in caplog.records if "learner process died" in r.getMessage()]
    assert len(died) == 1 and died[0].levelno == logging.ERROR
    started = time.monotonic()
    learner.close()  # no drain to wait for: quick
    assert time.monotonic() - started < 5.0 and gone(pid)


def test_healthz_shows_the_learner_process_and_frame_latency(tmp_path: Path) -> None:
    learner = OnlineLearner(config(tmp_path / "run", seed=7, max_steps=12))
    ops = OpsMonitor(summary_every_s=None)
    try:
        with BackgroundServer(
            BridgeSettings(port=0),
            ops.wrap(learner.controller_factory),
            health_extras=[ops.health, learner.health],
        ) as server:
            run_laps(
                server.url,
                ticks_per_cycle=10,
                sim=MockSim(None, "udacity", 0),
                options=ClientOptions(max_sim_s_per_lap=40.0, log=lambda line: None),
            )
            learner.learning_side.drain()
            with urllib.request.urlopen(server.http_url + "/healthz", timeout=5) as reply:
                health = json.load(reply)
    finally:
        learner.close()
    assert health["controller_errors"] == {}
    assert health["frame_latency_p50_ms"] is not None
    assert health["frame_latency_p99_ms"] is not None
    learning = health["learning"]
    assert learning["mode"] == "process" and learning["active"] and learning["stopped"] is None
    assert learning["episodes_saved"] == learning["episodes_done"] >= 1
    assert learning["last_checkpoint"] == str(learner.last_checkpoint)
    assert learning["last_save_s"] is not None and learning["queued"] == 0
    assert learning["updates"] > 0 and learning["replay_size"] == learning["total_steps"] > 0
    assert learning["errors"] == {}


def test_an_unknown_learning_mode_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(OnlineError, match="learn_in must be one of inline, thread, process"):
        OnlineLearner(config(tmp_path / "run", "gpu"))


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
@pytest.mark.parametrize("priority", ["idle", "normal"])
def test_the_learner_process_runs_at_its_priority(tmp_path: Path, priority: str) -> None:
    ours = os.sched_getscheduler(0)
    assert ours != os.SCHED_IDLE
    learner = OnlineLearner(config(tmp_path / "run", seed=5, learner_priority=priority))
    side = process_side(learner)
    try:
        drive(learner.controller_factory(), MockSim(None, "udacity", 3), 150)
        side.drain()  # the child's first report (its priority) is in by now
        pid = side.pid
        assert pid is not None
        expected = os.SCHED_IDLE if priority == "idle" else ours
        assert os.sched_getscheduler(pid) == expected
        assert os.sched_getscheduler(0) == ours  # the frames' priority is untouched
        health = learner.health()["learning"]
        assert health["learner_priority"] == priority and health["updates"] > 0
    finally:
        learner.close()


def test_an_unknown_learner_priority_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(OnlineError, match="learner_priority must be one of idle, normal"):
        OnlineLearner(config(tmp_path / "run", learner_priority="realtime"))
    with pytest.raises(ValueError, match="one of idle, normal"):
        lower_priority("realtime")
