"""The learners of agent/learner.py: the process learner has the inline learner's bits, resumes
bit for bit, reports its failures in one line and leaves no child behind; the sequential
learner is round nine's loop; the pipelined schedule acts one update behind it."""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agent import checkpoint
from agent.decision_step import Transition, store_and_learn
from agent.dqn import DQN, DQNConfig, TrainingDiverged
from agent.env import EnvConfig, LaneChangeEnv
from agent.learner import LearnerError, resolve
from agent.learner_process import ProcessLearner
from agent.replay import Batch, NStepAccumulator, SplitReplayBuffer
from agent.seeds import train_seed
from agent.state import GRID_SHAPE, vector_size
from agent.train import TrainArgs, TrainError, train

# Greedy from the start (epsilon 0), so that acting on an older update shows in the weights.
TINY = TrainArgs(
    episodes=2,
    seed=3,
    env=EnvConfig(max_steps=24),
    dqn=DQNConfig(
        learning_starts=12, batch_size=16, target_sync_steps=7, epsilon_start=0.0, n_step=2
    ),
)


def weights_hash(dqn: DQN) -> str:
    digest = hashlib.sha256()
    for net in (dqn.online, dqn.target):
        for value in net.state_dict().values():
            digest.update(value.numpy().tobytes())
    for index, state in sorted(dqn.optimizer.state_dict()["state"].items()):
        for key in sorted(state):  # a loaded Adam lists its entries in another order
            digest.update(f"{index}.{key}".encode())
            digest.update(torch.as_tensor(state[key]).numpy().tobytes())
    return digest.hexdigest()


def metrics(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every metric but the wall time (losses, rewards, speeds, counts)."""
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


def no_children_left() -> bool:
    return not multiprocessing.active_children()


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    torch.set_num_threads(1)
    out: dict[str, Any] = {}
    for name in ("process", "inline", "sequential"):
        folder = tmp_path_factory.mktemp(name)
        result = train(replace(TINY, learner=name, out=folder), progress=False)
        out[name] = (weights_hash(result.dqn), result.rows, result.dqn.counters())
    return out


def test_the_process_learner_has_the_inline_learners_bits(runs: dict[str, Any]) -> None:
    process, inline = runs["process"], runs["inline"]
    assert process[0] == inline[0]  # online, target and Adam's state, bit for bit
    assert metrics(process[1]) == metrics(inline[1])
    assert process[2] == inline[2] and process[2]["updates"] > 0
    assert process[2]["target_syncs"] == 48 // 7
    assert no_children_left()


def test_the_pipelined_schedule_acts_one_update_behind(runs: dict[str, Any]) -> None:
    # The same rules otherwise (same counts), but greedy actions on other weights.
    assert runs["sequential"][0] != runs["inline"][0]
    assert runs["sequential"][2] == runs["inline"][2]


def test_the_sequential_learner_is_the_plain_store_and_learn_loop(
    runs: dict[str, Any],
) -> None:
    # Round nine's loop, written out: act, step, store and learn at once.
    config = TINY.dqn
    dqn = DQN(config, seed=TINY.seed)
    replay = SplitReplayBuffer(config.replay_capacity, vector_size(config.state))
    rng = np.random.default_rng(TINY.seed)
    nstep = NStepAccumulator(config.n_step, config.gamma)
    env = LaneChangeEnv(TINY.env)
    for episode in range(TINY.episodes):
        obs, _ = env.reset(seed=train_seed(TINY.seed, episode))
        done = False
        while not done:
            action = dqn.act(obs, rng)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            transition = Transition(
                obs, action, float(reward), next_obs, terminated, truncated=truncated
            )
            store_and_learn(dqn, replay, rng, transition, nstep=nstep)
            obs, done = next_obs, terminated or truncated
    env.close()
    assert weights_hash(dqn) == runs["sequential"][0]


@pytest.mark.parametrize("name", ["process", "inline"])
def test_resume_is_bit_identical(name: str, runs: dict[str, Any], tmp_path: Path) -> None:
    args = replace(TINY, learner=name, out=tmp_path)
    train(replace(args, episodes=1), progress=False)
    resumed = train(replace(args, resume=True), progress=False)
    assert weights_hash(resumed.dqn) == runs[name][0]
    assert metrics(resumed.rows) == metrics(runs[name][1])
    assert no_children_left()


def test_learner_choices() -> None:
    assert resolve("auto", "cpu") == "process" and resolve("auto", "cuda") == "inline"
    with pytest.raises(ValueError, match="runs on CPU"):
        resolve("process", "cuda")
    with pytest.raises(TrainError, match="unknown learner 'nope'"):
        train(replace(TINY, learner="nope", out=Path("unused")), progress=False)


def batch(rows: int, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(
        grid=rng.uniform(-0.5, 1.0, (rows, *GRID_SHAPE)).astype(np.float32),
        vector=rng.uniform(0, 1, (rows, 3)).astype(np.float32),
        action=rng.integers(0, 3, rows).astype(np.int64),
        reward=rng.normal(size=rows).astype(np.float32),
        next_grid=rng.uniform(-0.5, 1.0, (rows, *GRID_SHAPE)).astype(np.float32),
        next_vector=rng.uniform(0, 1, (rows, 3)).astype(np.float32),
        done=np.zeros(rows, dtype=np.float32),
    )


def test_a_diverging_learner_raises_training_diverged_and_exits() -> None:
    # A huge learning rate: the first step sends the weights to ~1e30, every later loss is
    # non-finite, and the third skip in a row raises in the child.
    dqn = DQN(DQNConfig(batch_size=8, learning_rate=1e30))
    learner = ProcessLearner(dqn)
    try:
        with pytest.raises(TrainingDiverged, match="3 updates in a row") as raised:
            for step in range(5):
                learner.load(batch(8, seed=step))
                learner.start()
                learner.finish()
        assert len(str(raised.value).splitlines()) == 1
        assert dqn.updates == 1 and dqn.nonfinite_skipped == 2  # the counters came back
        learner.process.join(10)
        assert not learner.process.is_alive()  # the child exited on its own
    finally:
        learner.close()
    assert no_children_left()


def test_a_killed_learner_is_a_one_line_error() -> None:
    dqn = DQN(DQNConfig(batch_size=8))
    learner = ProcessLearner(dqn)
    try:
        learner.load(batch(8))
        learner.start()
        assert learner.finish() is not None
        assert learner.process.pid is not None
        os.kill(learner.process.pid, signal.SIGKILL)
        learner.load(batch(8, seed=1))
        with pytest.raises(LearnerError, match="learner process") as raised:
            learner.start()
            learner.finish()
        assert len(str(raised.value).splitlines()) == 1
    finally:
        learner.close()
    assert no_children_left()


def test_the_learner_exits_when_its_parent_dies(tmp_path: Path) -> None:
    script = textwrap.dedent(
        """
        import os, signal, sys
        from agent.dqn import DQN, DQNConfig
        from agent.learner_process import ProcessLearner

        if __name__ == "__main__":
            learner = ProcessLearner(DQN(DQNConfig(batch_size=8)))
            learner.pull()  # waits until the child is up
            print(learner.process.pid, flush=True)
            os.kill(os.getpid(), signal.SIGKILL)  # no cleanup of any kind
        """
    )
    path = tmp_path / "parent.py"
    path.write_text(script)
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), *sys.path])}
    done = subprocess.run(
        [sys.executable, str(path)], capture_output=True, text=True, timeout=120, env=env
    )
    assert done.returncode == -signal.SIGKILL, done.stderr
    child = int(done.stdout.split()[0])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and alive(child):
        time.sleep(0.1)
    assert not alive(child), "the learner outlived its parent"


def alive(pid: int) -> bool:
    """Whether `pid` runs (a zombie, dead but not reaped by pid 1, does not)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    state = next(line for line in status.splitlines() if line.startswith("State:"))
    return "Z" not in state.split()[1]


def test_divergence_in_training_keeps_the_last_good_checkpoint(tmp_path: Path) -> None:
    # No update in lap 1 (learning starts after it), so its checkpoint is good; lap 2 diverges.
    dqn = replace(TINY.dqn, learning_starts=30, learning_rate=1e30)
    with pytest.raises(TrainingDiverged):
        train(replace(TINY, learner="process", dqn=dqn, out=tmp_path), progress=False)
    assert checkpoint.latest(tmp_path / "checkpoints") == tmp_path / "checkpoints" / "ep-000000"
    checkpoint.load(tmp_path / "checkpoints" / "ep-000000")  # complete and verified
    assert no_children_left()
