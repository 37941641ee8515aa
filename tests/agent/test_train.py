"""A tiny training run end to end: smoke, determinism on CPU, resume equivalence, the model."""

from __future__ import annotations

import csv
import hashlib
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from agent import checkpoint, model_io
from agent.dqn import DQNConfig
from agent.env import EnvConfig, LaneChangeEnv
from agent.policy import DQNPolicy
from agent.train import TrainArgs, TrainError, traffic_cycle, train
from tests.agent.helpers import car, scene

TINY = TrainArgs(
    episodes=2,
    seed=4,
    learner="inline",  # the process learner's own tests: tests/agent/test_learner.py
    env=EnvConfig(max_steps=25),
    dqn=DQNConfig(learning_starts=16, batch_size=16, target_sync_steps=10),
)


def weights_hash(module: torch.nn.Module) -> str:
    digest = hashlib.sha256()
    for value in module.state_dict().values():
        digest.update(value.numpy().tobytes())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def straight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("straight")
    result = train(replace(TINY, out=out), progress=False)
    assert result.episodes_done == 2
    return out, weights_hash(result.dqn.online)


def test_smoke_run_writes_everything(straight: tuple[Path, str]) -> None:
    out, _ = straight
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == [0, 1]
    assert all(int(r["steps"]) == 25 for r in rows)
    assert int(rows[-1]["total_steps"]) == 50
    assert rows[-1]["loss_mean"] != ""  # learning started
    assert (out / "training.png").stat().st_size > 1000
    assert checkpoint.latest(out / "checkpoints") == out / "checkpoints" / "ep-000001"
    policy = DQNPolicy(model_io.load(out / "model.safetensors"))
    assert policy.act(scene(cars=(car(1, 1, 15.0, 30.0),))) in (0, 1, 2)


def test_same_seed_gives_identical_weights_on_cpu(
    straight: tuple[Path, str], tmp_path: Path
) -> None:
    again = train(replace(TINY, out=tmp_path), progress=False)
    assert weights_hash(again.dqn.online) == straight[1]


def test_resume_equals_a_straight_run(straight: tuple[Path, str], tmp_path: Path) -> None:
    train(replace(TINY, episodes=1, out=tmp_path), progress=False)
    with pytest.raises(TrainError):  # an existing run is never overwritten silently
        train(replace(TINY, out=tmp_path), progress=False)
    resumed = train(replace(TINY, out=tmp_path, resume=True), progress=False)
    assert resumed.episodes_done == 2
    assert weights_hash(resumed.dqn.online) == straight[1]


def test_tampered_model_is_refused(straight: tuple[Path, str], tmp_path: Path) -> None:
    out, _ = straight
    copy = tmp_path / "m.safetensors"
    data = bytearray((out / "model.safetensors").read_bytes())
    data[-1] ^= 0xFF
    copy.write_bytes(bytes(data))
    (tmp_path / "m.json").write_text((out / "model.json").read_text())
    with pytest.raises(model_io.ModelError, match="sha256"):
        model_io.load(copy)
    (tmp_path / "m.json").unlink()
    with pytest.raises(model_io.ModelError, match="manifest"):
        model_io.load(copy)


def test_a_traffic_curriculum_cycles_its_profiles_lap_by_lap(tmp_path: Path) -> None:
    args = replace(TINY, episodes=3, env=replace(TINY.env, traffic="udacity, dense"), out=tmp_path)
    assert traffic_cycle(args.env) == ["udacity", "dense"]
    seen: list[str] = []
    real_reset = LaneChangeEnv.reset

    def reset(env: LaneChangeEnv, **kwargs: object) -> object:
        seen.append(env.config.traffic)
        return real_reset(env, **kwargs)  # type: ignore[arg-type]

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(LaneChangeEnv, "reset", reset)
        result = train(args, progress=False)
    assert seen == ["udacity", "dense", "udacity"]
    assert result.episodes_done == 3
    assert result.figure_path is not None and result.figure_path.stat().st_size > 1000
    # One profile is one env: the plain run.
    assert traffic_cycle(TINY.env) == ["udacity"]
    with pytest.raises(TrainError, match="empty profile"):
        traffic_cycle(replace(TINY.env, traffic="udacity,,dense"))
