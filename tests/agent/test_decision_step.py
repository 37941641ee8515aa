"""One decision step: the in-process env (with the training loop) and online learning through
the bridge make the same transitions from the same frames, and learn the same weights."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agent import checkpoint
from agent.decision_step import Transition, store_and_learn
from agent.dqn import DQN, DQNConfig
from agent.env import EnvConfig, LaneChangeEnv
from agent.online import OnlineConfig, OnlineLearner
from agent.replay import SplitReplayBuffer
from agent.sim_telemetry import sim_telemetry
from mock_sim.api import MockSim

DECISIONS = 20


def env_transitions(
    traffic: str, seed: int, ticks: int, config: DQNConfig, split_rng: bool = False
) -> tuple[list[Transition], DQN]:
    """The training loop of agent/train.py over LaneChangeEnv, recording each transition
    (split_rng: replay sampling with its own Generator, as the background worker does)."""
    env = LaneChangeEnv(EnvConfig(traffic=traffic, ticks_per_cycle=ticks, max_steps=DECISIONS))
    dqn = DQN(config, seed=seed)
    replay = SplitReplayBuffer(config.replay_capacity)
    rng = np.random.default_rng(seed)
    sample_rng = np.random.default_rng([seed, 1]) if split_rng else rng
    obs, _ = env.reset(seed=seed)
    out: list[Transition] = []
    done = False
    while not done:
        action = dqn.act(obs, rng)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        transition = Transition(obs, action, float(reward), next_obs, terminated)
        store_and_learn(dqn, replay, sample_rng, transition)
        out.append(transition)
        obs, done = next_obs, terminated or truncated
    return out, dqn


def online_transitions(
    out: Path, traffic: str, seed: int, ticks: int, config: DQNConfig, learn_in: str
) -> tuple[list[Transition], OnlineLearner]:
    """The same world driven frame by frame through an OnlineLearner's controller."""
    learner = OnlineLearner(
        OnlineConfig(out=out, seed=seed, dqn=config, max_steps=DECISIONS, learn_in=learn_in)  # type: ignore[arg-type]
    )
    recorded: list[Transition] = []
    submit = learner.learning_side.submit

    def record(transition: Transition) -> None:
        recorded.append(transition)
        submit(transition)

    learner.learning_side.submit = record  # type: ignore[method-assign]
    controller = learner.controller_factory()
    sim = MockSim(None, traffic, seed)
    for _ in range(2000):
        if len(recorded) >= DECISIONS:
            break
        control = controller.on_telemetry(sim_telemetry(sim))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks)
    learner.close()
    return recorded, learner


def assert_same(a: list[Transition], b: list[Transition]) -> None:
    assert len(a) == len(b) == DECISIONS
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        for key in ("grid", "vector"):
            assert np.array_equal(x.obs[key], y.obs[key]), (i, key)
            assert np.array_equal(x.next_obs[key], y.next_obs[key]), (i, key)
        assert (x.action, x.reward, x.terminated) == (y.action, y.reward, y.terminated), i


def rewards_vary(transitions: list[Transition]) -> bool:
    return len({t.reward for t in transitions}) > 3 and len({t.action for t in transitions}) == 3


@pytest.mark.parametrize(("traffic", "seed", "ticks"), [("udacity", 3, 10), ("dense", 8, 5)])
def test_env_and_online_learning_make_the_same_transitions_and_weights(
    tmp_path: Path, traffic: str, seed: int, ticks: int
) -> None:
    config = DQNConfig(learning_starts=8, batch_size=8, replay_capacity=500, epsilon_decay=0.95)
    env_side, env_dqn = env_transitions(traffic, seed, ticks, config)
    online_side, learner = online_transitions(tmp_path, traffic, seed, ticks, config, "inline")
    assert_same(env_side, online_side)
    assert rewards_vary(env_side)  # greedy and random actions, several reward cases
    assert learner.dqn.updates == env_dqn.updates > 0
    for name, value in env_dqn.online.state_dict().items():
        assert torch.equal(learner.dqn.online.state_dict()[name], value), name


@pytest.mark.parametrize("learn_in", ["thread", "process"])
def test_worker_learning_makes_the_same_transitions_and_weights(
    tmp_path: Path, learn_in: str
) -> None:
    # Pure exploration: the actions do not depend on how far the worker's weights have got; the
    # worker (thread or learner process) then stores and learns the same transitions in the
    # same order, sampling the replay with its own Generator.
    config = DQNConfig(learning_starts=8, batch_size=8, replay_capacity=500, epsilon_min=1.0)
    env_side, env_dqn = env_transitions("udacity", 5, 10, config, split_rng=True)
    online_side, learner = online_transitions(tmp_path, "udacity", 5, 10, config, learn_in)
    assert_same(env_side, online_side)
    assert learner.learning_side.mode == learn_in
    counters = learner.learning_side.counters()
    assert counters["steps"] == env_dqn.steps == DECISIONS
    assert counters["updates"] == env_dqn.updates > 0
    rows: list[dict[str, Any]] = learner.rows
    assert [r["end_reason"] for r in rows] == ["decision cap"]
    assert rows[0]["total_steps"] == DECISIONS and (tmp_path / "metrics.csv").is_file()
    # The episode-end checkpoint (written by the worker) holds the env's weights.
    found = checkpoint.latest(tmp_path / "checkpoints")
    assert found is not None and learner.last_checkpoint == found
    saved, _, _ = checkpoint.load(found)
    for name, value in env_dqn.online.state_dict().items():
        assert torch.equal(saved.online.state_dict()[name], value), name
    learner.learning_side.refresh()  # and decisions now act with them
    acting = learner.learning_side.acting.online.state_dict()
    for name, value in env_dqn.online.state_dict().items():
        assert torch.equal(acting[name], value), name
