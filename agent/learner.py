"""Who takes a training run's gradient steps, and when (the schedule of agent/train.py).

The training loop hands its learner one sampled batch at a time. `load(batch)` right after the
decision that made the update due (it computes the batch's target-net values there, beside the
update still running), `start()` just before the next env step, `finish()` after it (the loss,
or None). Between `finish()` and the next `start()` the learner is idle, so the loop may read
the online net (to act, or to copy it to the target, which the loop owns) without a lock.

- `InlineLearner`: the gradient step in this process, in `start()`. The same schedule and the
  same bits as the process learner, with no second process (tests, `--device cuda`).
- `ProcessLearner` (agent/learner_process.py): the gradient step in a child process, beside the
  env step; the CPU default, since the env and the update then use both cores.
- `SequentialLearner`: the whole update in `load()`, so the next decision already acts on it:
  the schedule of round nine and before (its bits), one update fresher and slower.
"""

from __future__ import annotations

from typing import Protocol

import torch

from agent.dqn import DQN
from agent.replay import Batch

LEARNERS = ("auto", "process", "inline", "sequential")


class LearnerError(RuntimeError):
    """The learner process failed or vanished (the CLI prints it in one line)."""


class Learner(Protocol):
    def load(self, batch: Batch) -> None:
        """The batch of the next update (sampled by the loop, in its rng order), with its
        target-net values computed now (after any target sync of this step)."""

    def start(self) -> None:
        """Begin the loaded update, if any."""

    def finish(self) -> float | None:
        """Wait for the started update; its loss (None: nothing started, or skipped as
        non-finite). Idempotent until the next start. May raise TrainingDiverged or
        LearnerError."""

    def pull(self) -> None:
        """Bring Adam's state and the update counters into the loop's DQN, so that a
        checkpoint of it holds everything (at an episode's end, idle)."""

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
    """The pipelined schedule without a second process."""

    def __init__(self, dqn: DQN) -> None:
        self.dqn = dqn
        self._loaded: tuple[Batch, torch.Tensor] | None = None
        self._loss: float | None = None

    def load(self, batch: Batch) -> None:
        self._loaded = (batch, self.dqn.target_values(batch))

    def start(self) -> None:
        if self._loaded is not None:
            (batch, next_target), self._loaded = self._loaded, None
            self._loss = self.dqn.update(batch, next_target)

    def finish(self) -> float | None:
        loss, self._loss = self._loss, None
        return loss

    def pull(self) -> None:
        """Nothing to bring: this process holds everything."""

    def close(self) -> None:
        self._loaded = None


class SequentialLearner(InlineLearner):
    """Round nine's schedule: the update runs as soon as its batch is sampled."""

    def load(self, batch: Batch) -> None:
        self._loss = self.dqn.update(batch)

    def start(self) -> None:
        """Nothing to begin: `load` took the step."""
