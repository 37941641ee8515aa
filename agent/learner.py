"""Who takes a training run's gradient steps, and when (the schedule of agent/train.py).

The training loop hands its learner one sampled batch at a time: `load(batch)` right after the
decision that made the update due, `start()` just before the next env step and `finish()` just
after it (the loss, or None). Between `finish()` and the next `start()` the learner is idle, so
the loop may read the online net (to act) and copy it to the target without a lock.

- `InlineLearner`: the gradient step in this process, in `finish()`. The same schedule and
  the same bits as the process learner, with no second process (tests, `--device cuda`).
- `ProcessLearner` (agent/learner_process.py): the gradient step in a child process, beside the
  env step; the CPU default, since the env and the update then use both cores.
- `SequentialLearner`: the gradient step in `load()`, so the next decision already acts on it:
  the schedule of round nine and before (its bits), one update fresher and about 30 % slower.
"""

from __future__ import annotations

from typing import Protocol

from agent.dqn import DQN
from agent.replay import Batch

LEARNERS = ("auto", "process", "inline", "sequential")


class LearnerError(RuntimeError):
    """The learner process failed or vanished (the CLI prints it in one line)."""


class Learner(Protocol):
    def load(self, batch: Batch) -> None:
        """The batch of the next update (sampled by the loop, in its rng order)."""

    def start(self) -> None:
        """Begin the loaded update, if any."""

    def finish(self) -> float | None:
        """Wait for the started update; its loss (None: nothing loaded, or skipped as
        non-finite). May raise TrainingDiverged or LearnerError."""

    def sync_target(self) -> None:
        """Copy the online net to the target (the loop counts the copies)."""

    def pull(self) -> None:
        """Bring the target net, Adam's state and the update counters into the loop's DQN,
        so that a checkpoint of it holds everything (at an episode's end, idle)."""

    def close(self) -> None:
        """Stop; idempotent."""


def resolve(name: str, device: str) -> str:
    """The learner a run uses: "auto" is the process learner on CPU, inline on CUDA (the GPU
    step leaves the CPU free for the env anyway, and CUDA tensors do not share as simply)."""
    if name not in LEARNERS:
        raise ValueError(f"unknown learner {name!r}; choose from {', '.join(LEARNERS)}")
    if name == "auto":
        return "process" if device == "cpu" else "inline"
    if name == "process" and device != "cpu":
        raise ValueError("--learner process runs on CPU; use --learner inline with --device cuda")
    return name


def open_learner(name: str, dqn: DQN) -> Learner:
    """The learner `name` (resolved: process, inline or sequential) around `dqn`."""
    if name == "process":
        from agent.learner_process import ProcessLearner

        return ProcessLearner(dqn)
    if name == "sequential":
        return SequentialLearner(dqn)
    return InlineLearner(dqn)


class InlineLearner:
    """The pipelined schedule without a second process: the update runs in `finish()`."""

    def __init__(self, dqn: DQN) -> None:
        self.dqn = dqn
        self._batch: Batch | None = None

    def load(self, batch: Batch) -> None:
        self._batch = batch

    def start(self) -> None:
        """Nothing to begin: the step is taken in `finish()`, after the env step."""

    def finish(self) -> float | None:
        batch, self._batch = self._batch, None
        return None if batch is None else self.dqn.update(batch)

    def sync_target(self) -> None:
        self.dqn.sync_target()

    def pull(self) -> None:
        """Nothing to bring: this process holds everything."""

    def close(self) -> None:
        self._batch = None


class SequentialLearner(InlineLearner):
    """Round nine's schedule: the update runs as soon as its batch is sampled."""

    def __init__(self, dqn: DQN) -> None:
        super().__init__(dqn)
        self._loss: float | None = None

    def load(self, batch: Batch) -> None:
        self._loss = self.dqn.update(batch)

    def finish(self) -> float | None:
        loss, self._loss = self._loss, None
        return loss
