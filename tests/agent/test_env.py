"""The Gymnasium env over MockSim + the planner's controller."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from agent.env import EnvConfig, LaneChangeEnv
from planner.actions import Action


@pytest.fixture(scope="module")
def env() -> LaneChangeEnv:
    return LaneChangeEnv(EnvConfig(max_steps=12))


def test_passes_gymnasiums_env_checker(env: LaneChangeEnv) -> None:
    check_env(env, skip_render_check=True)


def test_one_step_is_one_decision_period(env: LaneChangeEnv) -> None:
    obs, info = env.reset(seed=5)
    assert env.observation_space.contains(obs)
    t0 = info["sim_time_s"]
    obs, reward, terminated, truncated, info = env.step(int(Action.KEEP))
    assert env.observation_space.contains(obs)
    assert not terminated and not truncated
    # The controller's decision period is 1 s of simulated time.
    assert info["sim_time_s"] - t0 == pytest.approx(1.0, abs=0.25)
    assert info["asked"] == 0 and info["taken"] == 0 and not info["illegal"]
    # Normal drive: the speed term only.
    assert reward == pytest.approx(0.04 * (info["mean_speed_mph"] - 25.0))


def test_illegal_change_is_penalised_and_the_car_stays(env: LaneChangeEnv) -> None:
    env.reset(seed=5)
    assert env.controller is not None
    lane = env.controller.lane
    illegal = Action.LEFT if lane == 0 else Action.RIGHT if lane == 2 else None
    if illegal is None:  # start lane is the middle one: move to an edge lane first
        for _ in range(10):
            _, _, _, _, info = env.step(int(Action.LEFT))
            if env.controller.lane == 0:
                break
        illegal = Action.LEFT
    assert env.controller.lane in (0, 2)
    _, reward, _, _, info = env.step(int(illegal))
    assert info["illegal"] and info["taken"] == int(Action.KEEP)
    assert reward == -5.0 or info["collision"]


def test_episode_truncates_at_max_steps_with_a_summary(env: LaneChangeEnv) -> None:
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(int(rng.integers(0, 3)))
        steps += 1
        assert not terminated
        if truncated or steps > 20:
            break
    assert truncated and steps == 12
    summary = info["episode"]
    assert summary["steps"] == 12 and not summary["completed_lap"]
    assert {"avg_speed_mph", "lane_changes", "vetoes", "monitor_incidents"} <= set(summary)


def test_same_seed_same_episode() -> None:
    def run() -> list[float]:
        env = LaneChangeEnv(EnvConfig(max_steps=8))
        env.reset(seed=9)
        rng = np.random.default_rng(1)
        return [env.step(int(rng.integers(0, 3)))[1] for _ in range(8)]

    assert run() == run()
