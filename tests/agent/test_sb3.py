"""Stable-Baselines3 trains on our env unchanged, and its model drives as `--policy sb3:PATH`."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import DQN
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.logger import Logger

from agent.env import EnvConfig, LaneChangeEnv
from agent.sb3_policy import SB3Policy, SB3PolicyError
from lanechange.policies import make_controller_factory
from tests.agent.helpers import car, scene


def test_the_env_passes_sb3s_checker_without_warnings() -> None:
    env = LaneChangeEnv(EnvConfig(max_steps=5))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        check_env(env)


def test_sb3_dqn_trains_a_few_hundred_steps_and_drives(tmp_path: Path) -> None:
    env = LaneChangeEnv(EnvConfig(max_steps=60))
    model = DQN(
        "MultiInputPolicy", env, learning_starts=50, buffer_size=1000, batch_size=16, seed=0
    )
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a /tmp dir
    model.learn(total_timesteps=200)
    path = tmp_path / "dqn.zip"
    model.save(str(path))
    policy = SB3Policy.from_file(path)
    assert policy.state == "paper"
    assert policy.act(scene(cars=(car(1, 1, 15.0, 30.0),))) in (0, 1, 2)
    controller = make_controller_factory(f"sb3:{path}")()
    assert controller.safety_check and isinstance(controller.policy, SB3Policy)


def test_a_file_that_is_not_an_sb3_model_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SB3PolicyError) as error:
        SB3Policy.from_file(bad)
    assert "cannot load SB3 model" in str(error.value)
    assert len(str(error.value).splitlines()) == 1
