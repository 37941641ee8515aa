"""Online learning through the bridge (issue 6, item 4): `serve --train`.

In-process tests feed the mock's telemetry straight into the learner's controllers (no socket);
the end-to-end tests drive a bridge over the websocket with the mock simulator, disconnecting
and reconnecting in the middle of a lap.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agent import checkpoint, model_io
from agent.dqn import DQNConfig
from agent.online import METRIC_FIELDS, LapProgress, OnlineConfig, OnlineError, OnlineLearner
from agent.policy import DQNPolicy
from agent.replay import SplitReplayBuffer
from agent.rollout import load_track
from bridge.ops import OpsMonitor
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from mock_sim.api import MockSim
from mock_sim.client import ClientOptions, run_laps
from planner.lane_controller import LaneChangeController
from planner.messages import Control, Telemetry

ROOT = Path(__file__).resolve().parents[2]
SMALL_DQN = DQNConfig(learning_starts=8, batch_size=8, replay_capacity=2000)
QUIET = ClientOptions(log=lambda line: None)


def small_config(out: Path, **overrides: Any) -> OnlineConfig:
    return OnlineConfig(out=out, dqn=SMALL_DQN, **overrides)


def drive(
    controller: Any,
    sim: MockSim,
    frames: int,
    ticks: int = 10,
    edit: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> list[Control]:
    """Feed `frames` mock frames through a controller in-process, like the bridge would."""
    controls = []
    for _ in range(frames):
        raw = sim.telemetry()
        control = controller.on_telemetry(Telemetry.model_validate(edit(raw) if edit else raw))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks)
        controls.append(control)
    return controls


def last_reward(replay: SplitReplayBuffer, action: int) -> float:
    side = replay.keep if action == 0 else replay.change
    return float(side.reward[(side.position - 1) % side.capacity])


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


# ---- lap detection ----------------------------------------------------------------------


def test_lap_progress_unwraps_s_and_ignores_glitches() -> None:
    lap = LapProgress(max_s=1000.0)
    s = 990.0
    lap.add(s)
    for _ in range(10):  # 10 m per frame across the wrap
        s = (s + 10.0) % 1000.0
        lap.add(s)
    assert lap.progress_m == pytest.approx(100.0)
    lap.add(0.0)  # the start/finish glitch: s reads 0 for a frame...
    lap.add(s + 10.0)  # ...then is back where the car is
    assert lap.ignored_jumps == 2
    assert lap.progress_m == pytest.approx(100.0)
    s += 9.0
    lap.add(s)  # a small step back (s noise) counts negative
    assert lap.progress_m == pytest.approx(99.0)
    assert not lap.lap_done
    for _ in range(89):
        s = (s + 10.0) % 1000.0
        lap.add(s)
    assert lap.progress_m == pytest.approx(989.0) and not lap.lap_done
    lap.add(s + 1.0)  # within 10 m of a loop: done (a simulator may stop at the line)
    assert lap.lap_done
    lap.next_lap()
    assert lap.progress_m == pytest.approx(-10.0) and not lap.lap_done


# ---- in-process -------------------------------------------------------------------------


def test_rewards_come_from_telemetry_positions_collision_is_minus_10(tmp_path: Path) -> None:
    learner = OnlineLearner(small_config(tmp_path / "run"))
    controller = learner.controller_factory()
    sim = MockSim(None, "udacity", 5)
    for _ in range(200):  # to the first decision
        drive(controller, sim, 1)
        if learner._pending is not None:
            break
    pending = learner._pending
    assert pending is not None and learner.dqn.steps == 0

    def ram(raw: dict[str, Any]) -> dict[str, Any]:  # a reported car right on the ego
        car = [999, raw["x"], raw["y"], 0.0, 0.0, raw["s"], raw["d"]]
        return {**raw, "sensor_fusion": [*raw["sensor_fusion"], car]}

    drive(controller, sim, 1, edit=ram)
    for _ in range(50):  # to the next decision: the first transition closes
        drive(controller, sim, 1)
        if learner.dqn.steps == 1:
            break
    assert learner.dqn.steps == 1
    assert last_reward(learner.replay, pending.action) == -10.0
    assert learner.episode.collision_decisions == 1
    for _ in range(50):  # a period without contact scores from the speed (Eq. 7)
        drive(controller, sim, 1)
        if learner.dqn.steps == 2:
            break
    second = learner.replay.keep.size + learner.replay.change.size
    assert second == 2
    assert learner.episode.collision_decisions == 1


def test_learning_errors_never_stop_the_car(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    learner = OnlineLearner(small_config(tmp_path / "run"))

    def broken(batch: Any) -> float:
        raise RuntimeError("gradient step broke")

    monkeypatch.setattr(learner.dqn, "update", broken)
    controller = learner.controller_factory()
    controls = drive(controller, MockSim(None, "udacity", 1), 150)
    assert all(len(c.next_x) > 0 for c in controls)
    errors = learner.health()["learning"]["errors"]
    assert errors.get("RuntimeError", 0) >= 2
    logged = [r for r in caplog.records if "online learning error" in r.getMessage()]
    assert len(logged) == 1
    assert controller.inner.stats.decisions >= 10  # decisions went on (KEEP when learning fails)


def test_resume_continues_the_run_and_a_second_fresh_run_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "run"
    learner = OnlineLearner(small_config(out, max_steps=3, seed=4))
    controller = learner.controller_factory()
    sim = MockSim(None, "udacity", 2)
    for _ in range(300):
        drive(controller, sim, 1)
        if learner.rows:
            break
    assert [r["end_reason"] for r in learner.rows] == ["decision cap"]
    with pytest.raises(OnlineError, match="--resume"):
        OnlineLearner(small_config(out, max_steps=3))
    with pytest.raises(OnlineError, match="not both"):
        OnlineLearner(small_config(out, resume=True, init_model=out / "model.safetensors"))
    resumed = OnlineLearner(small_config(out, max_steps=3, resume=True))
    assert resumed.episode.index == 1
    assert resumed.dqn.steps == learner.rows[0]["total_steps"] == 3
    assert len(resumed.replay) == 3 and resumed.rows == learner.rows
    for name, value in learner.dqn.online.state_dict().items():
        assert torch.equal(resumed.dqn.online.state_dict()[name], value)
    drive(resumed.controller_factory(), MockSim(None, "udacity", 3), 120)
    episodes = [r["episode"] for r in resumed.rows]
    assert len(episodes) >= 2 and episodes == list(range(len(episodes)))
    assert [r["episode"] for r in read_rows(out / "metrics.csv")] == [str(e) for e in episodes]
    assert resumed.rows[1]["total_steps"] == 6


def test_a_reconnect_continues_the_lap_unless_the_car_was_moved(tmp_path: Path) -> None:
    learner = OnlineLearner(small_config(tmp_path / "run"))
    sim = MockSim(None, "udacity", 6)
    drive(learner.controller_factory(), sim, 100)  # 20 s, then the connection is gone
    driven = learner.episode.distance_m
    assert driven > 100 and learner.episode.steps > 0
    drive(learner.controller_factory(), sim, 20)  # same car, same place: the lap goes on
    assert learner.rows == [] and learner.episode.distance_m > driven
    assert learner.dropped_transitions == 1  # the decision open at the disconnect
    # A restarted simulator: the car is back at the start line.
    drive(learner.controller_factory(), MockSim(None, "udacity", 7), 10)
    assert [r["end_reason"] for r in learner.rows] == ["car moved"]
    assert float(learner.rows[0]["distance_m"]) > driven
    assert learner.episode.index == 1 and learner.episode.distance_m < 50
    assert learner.progress.progress_m == pytest.approx(learner.episode.distance_m)


def test_starting_from_a_model_copies_its_weights_and_explores_little(tmp_path: Path) -> None:
    source = OnlineLearner(small_config(tmp_path / "a", seed=1))
    model = model_io.export(source.dqn.online, tmp_path / "m" / "model.safetensors")
    learner = OnlineLearner(small_config(tmp_path / "b", seed=2, init_model=model))
    for net in (learner.dqn.online, learner.dqn.target):
        for name, value in source.dqn.online.state_dict().items():
            assert torch.equal(net.state_dict()[name], value)
    assert learner.dqn.epsilon == pytest.approx(0.1)
    with pytest.raises(OnlineError, match="not found"):
        OnlineLearner(small_config(tmp_path / "c", init_model=tmp_path / "missing.safetensors"))


def random_online_drive(out: Path, safety_check: bool) -> tuple[MockSim, OnlineLearner]:
    """100 s of epsilon = 1 decisions on the mock (3 ticks a frame, as `run_laps` drives it),
    with a reconnect of the same car 40 s in. Dense traffic: since issue 9's fixes udacity
    traffic no longer gives an unchecked random drive of 100 s the chance to collide (it did
    not in 200 s), so the control arm below would prove nothing there."""
    learner = OnlineLearner(OnlineConfig(out=out, safety_check=safety_check, seed=2))
    sim = MockSim(None, "dense", 2)
    drive(learner.controller_factory(), sim, round(40.0 / 0.06), ticks=3)
    drive(learner.controller_factory(), sim, round(60.0 / 0.06), ticks=3)
    return sim, learner


def test_random_online_decisions_go_through_the_safety_check(tmp_path: Path) -> None:
    # The learner's epsilon-greedy actions are applied through the controller's safety check
    # (never around it), also after a reconnect: no collision by the mock's ground truth...
    sim, learner = random_online_drive(tmp_path / "on", safety_check=True)
    assert learner.dqn.epsilon > 0.95 and learner.connections == 2
    # Many changes asked, some made, many refused (dense traffic: few openings; since round
    # five the check also refuses a change beside a far-lane car that may cut in, and one
    # behind a car that may brake fully: 1 made of 65 asked).
    assert learner.episode.asked_changes > 25 and learner.episode.lane_changes >= 1
    assert learner.episode.vetoes > 10
    assert sim.collisions == 0 and learner.episode.collision_decisions == 0
    # ...while the same drive without the check does collide (the scenario can catch it).
    unchecked, _ = random_online_drive(tmp_path / "off", safety_check=False)
    assert unchecked.collisions > 0


# ---- over the websocket -----------------------------------------------------------------


def test_online_learning_over_the_websocket_survives_a_reconnect(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    out = tmp_path / "online"
    learner = OnlineLearner(small_config(out, max_steps=12, seed=7))
    ops = OpsMonitor(summary_every_s=None)
    sim = MockSim(None, "udacity", 0)  # one simulator world across both connections
    with BackgroundServer(
        BridgeSettings(port=0),
        ops.wrap(learner.controller_factory),
        health_extras=[ops.health, learner.health],
    ) as server:
        # The simulator goes away after 20 s of driving (mid-lap), then comes back.
        first = run_laps(
            server.url,
            ticks_per_cycle=10,
            sim=sim,
            options=ClientOptions(max_sim_s_per_lap=20.5, log=lambda line: None),
        )
        assert not first[-1]["completed_lap"] and learner.connections == 1
        run_laps(
            server.url,
            ticks_per_cycle=10,
            sim=sim,
            options=ClientOptions(max_sim_s_per_lap=25.0, log=lambda line: None),
        )
        with urllib.request.urlopen(server.http_url + "/healthz", timeout=5) as reply:
            health = json.load(reply)
    assert health["controller_errors"] == {} and health["connections_total"] == 2
    assert health["manuals_sent"] == health["null_frames"]  # every data frame got a control
    learning = health["learning"]
    assert learning["connections"] == 2 and learning["dropped_transitions"] == 1
    assert learning["errors"] == {}
    # Every decision became a stored transition, except the one dropped at the disconnect and
    # the one still open: nothing mixes the two connections, nothing is lost otherwise.
    open_now = int(learner._pending is not None)
    assert health["decisions"] == learner.dqn.steps + 1 + open_now
    assert len(learner.replay) == learner.dqn.steps
    assert learner.dqn.updates > 0

    rows = read_rows(out / "metrics.csv")
    assert len(rows) >= 2 and list(rows[0]) == list(METRIC_FIELDS)
    assert rows[0]["end_reason"] == "decision cap" and rows[0]["steps"] == "12"
    assert rows[0]["connections"] == "2" and rows[0]["dropped_transitions"] == "1"
    assert float(rows[0]["sim_time_s"]) > 15 and float(rows[0]["avg_speed_mph"]) > 20

    found = checkpoint.latest(out / "checkpoints")
    assert found is not None and found.name == f"ep-{len(rows) - 1:06d}"
    dqn, replay, state = checkpoint.load(found)
    assert dqn.steps == int(rows[-1]["total_steps"]) and len(replay) == dqn.steps
    assert state["trainer"]["mode"] == "online" and len(state["trainer"]["metrics"]) == len(rows)
    network = model_io.load(out / "model.safetensors")
    for name, value in dqn.online.state_dict().items():
        assert torch.equal(network.state_dict()[name], value)
    # The exported model drives as the rule-based DQN (serve --policy rule-based-dqn --model).
    controller = LaneChangeController(
        load_track(None), DQNPolicy.from_file(out / "model.safetensors"), safety_check=True
    )
    controls = drive(controller, MockSim(None, "udacity", 9), 40)
    assert controller.stats.decisions > 0 and all(len(c.next_x) > 0 for c in controls)
    assert not [r for r in caplog.records if r.exc_info]  # no traceback anywhere


# ---- the command, a whole lap -----------------------------------------------------------


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_healthy(url: str, process: subprocess.Popen[str], timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(f"serve exited early: {process.communicate()[1][-2000:]}")
        try:
            with urllib.request.urlopen(url, timeout=1) as reply:
                return dict(json.load(reply))
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"{url} not healthy within {timeout_s} s")


@pytest.mark.slow
def test_serve_train_learns_a_whole_lap_across_a_reconnect(tmp_path: Path) -> None:
    out = tmp_path / "online"
    port = free_port()
    command = [sys.executable, "-m", "lanechange", "serve", "--train", "--out", str(out)]
    command += ["--port", str(port), "--seed", "3"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        wait_healthy(f"http://127.0.0.1:{port}/healthz", process, 60.0)
        url = f"ws://127.0.0.1:{port}"
        sim = MockSim(None, "udacity", 11)
        run_laps(  # 100 s into the lap the simulator disconnects...
            url,
            ticks_per_cycle=10,
            sim=sim,
            options=ClientOptions(max_sim_s_per_lap=100.0, log=lambda line: None),
        )
        laps = run_laps(url, ticks_per_cycle=10, sim=sim, options=QUIET)  # ...and comes back
        assert laps[-1]["completed_lap"]
        health = wait_healthy(f"http://127.0.0.1:{port}/healthz", process, 10.0)
    finally:
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=30)
    assert process.returncode == 0, stderr[-2000:]
    assert "Traceback" not in stderr
    assert "episode 0 ended (lap)" in stderr
    assert "dropped the open transition" in stderr
    assert health["learning"]["episodes_done"] == 1 and health["decisions"] > 100
    rows = read_rows(out / "metrics.csv")
    assert len(rows) == 1
    row = rows[0]
    assert row["end_reason"] == "lap" and row["completed_lap"] == "True"
    assert row["connections"] == "2" and row["dropped_transitions"] == "1"
    lap_m = load_track(None).max_s
    assert lap_m - 10 <= float(row["distance_m"]) < lap_m + 10
    assert int(row["updates"]) > 0 and row["loss_mean"] != ""
    assert np.isfinite(float(row["reward_sum"]))
    dqn, replay, _ = checkpoint.load(out / "checkpoints" / "ep-000000")
    assert dqn.steps == int(row["total_steps"]) == len(replay)
    model_io.load(out / "model.safetensors")
