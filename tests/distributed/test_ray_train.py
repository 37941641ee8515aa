"""`lanechange train --actors N`: Ape-X actors on Ray, one learner with the usual run files."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from agent import checkpoint, model_io
from agent.distributed.apex import ApexArgs, ApexTrainer
from agent.dqn import DQNConfig
from agent.env import EnvConfig
from agent.train import TrainArgs, TrainError, train

SMALL_DQN = DQNConfig(learning_starts=16, batch_size=16, target_sync_steps=50)


def small_args(out: Path, episodes: int, **env: Any) -> TrainArgs:
    return TrainArgs(
        episodes=episodes,
        seed=4,
        out=out,
        env=replace(EnvConfig(max_steps=12), **env),
        dqn=SMALL_DQN,
    )


def metrics(out: Path) -> list[dict[str, str]]:
    with open(out / "metrics.csv") as handle:
        return list(csv.DictReader(handle))


def test_two_actor_run_writes_loadable_checkpoints_and_resumes(
    ray_local: Any, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    apex = ApexArgs(actors=2, chunk_steps=5, push_every=4)
    first = ApexTrainer(small_args(out, 3), apex, progress=False).run()
    assert first.episodes_done == 3
    assert first.dqn.updates > 0  # the learner learned from the actors' transitions
    dqn, replay, state = checkpoint.load(checkpoint.latest(out / "checkpoints"))
    assert len(replay) == dqn.steps >= 36  # every transition the actors sent (3 x 12, or more)
    assert state["trainer"]["distributed"]["actors"] == 2
    model_io.load(out / "model.safetensors")
    assert (out / "training.png").stat().st_size > 0
    rows = metrics(out)
    assert [int(r["episode"]) for r in rows] == [0, 1, 2]
    assert {r["actor"] for r in rows} <= {"0", "1"}
    assert all(int(r["steps"]) == 12 for r in rows)
    resumed = ApexTrainer(replace(small_args(out, 5), resume=True), apex, progress=False).run()
    assert resumed.episodes_done == 5
    rows_after = metrics(out)
    assert rows_after[:3] == rows
    assert resumed.dqn.steps > dqn.steps
    laps = [int(r["lap"]) for r in rows_after]
    assert len(set(laps)) == 5  # no lap seed reused across the resume
    # Resuming it without --actors is refused in one line, and the run is left as it was.
    with pytest.raises(TrainError, match="trained with --actors 2; resume it with --actors 2"):
        train(replace(small_args(out, 6), resume=True), progress=False)
    assert metrics(out) == rows_after


def test_killing_an_actor_mid_lap_does_not_end_the_run(ray_local: Any, tmp_path: Path) -> None:
    killed: list[int] = []

    def kill_once(trainer: ApexTrainer, index: int) -> None:
        # On the first chunk back, from either actor: actor 1 always holds a lap then, with a
        # chunk of it in flight. (Waiting for actor 1's own chunk raced: under load actor 0
        # could finish every lap before actor 1's first chunk came back.)
        lap = trainer.laps[1]
        if not killed and lap is not None:
            ray_local.kill(trainer.actors[1])
            killed.append(lap.lap)

    apex = ApexArgs(actors=2, chunk_steps=4, push_every=4)
    trainer = ApexTrainer(small_args(tmp_path / "run", 3), apex, progress=False, on_chunk=kill_once)
    result = trainer.run()
    assert killed, "the test never found actor 1 mid-lap"
    assert result.episodes_done == 3
    assert trainer.restarts == 1 and trainer.lost_laps == 1
    finished = [int(r["lap"]) for r in metrics(tmp_path / "run")]
    assert killed[0] not in finished  # the killed actor's lap is lost, the run went on
    assert checkpoint.latest(tmp_path / "run" / "checkpoints") is not None
