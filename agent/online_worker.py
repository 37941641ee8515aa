"""Where online learning's "store, maybe learn" runs: on the frame's thread, or in a worker.

`InlineLearning` runs `store_and_learn` (agent/decision_step.py) and the episode-end jobs at
once, on the caller's thread: deterministic, the library default and what the tests compare
with the in-process env. `BackgroundLearning` hands them to one worker thread through a queue,
so a frame never waits on a gradient step or a checkpoint (but the worker's Python work holds
the GIL; agent/online_process.py's learner process, what `serve --train` uses, does not):

- the worker owns the training side: the DQN's online and target nets, the optimizer, the
  replay and its own sampling Generator; jobs run in the order they were handed over, so an
  episode-end checkpoint holds exactly the transitions of the frames before it;
- decisions act with `acting`, a copy of the online net that the frame thread refreshes from
  the newest weights the worker published (`refresh`, between frames); it is never locked and
  never written to while the worker steps (torch releases the GIL inside its kernels);
- a learning error is reported once per kind and learning goes on; `TrainingDiverged` stops
  learning (the car keeps driving greedily).

The interface `OnlineLearner` uses (all three sides): `submit(transition)`,
`end_episode(EpisodeEnd)` (the row and checkpoint, after everything submitted before it),
`refresh()`, `greedy(obs)`, `drain()`, `close()`, `queue_size()`, `counters()`, `update_ms`,
`learning`, `mode`, and the episode-end results `rows`, `last_checkpoint`, `last_save_s`.
"""

from __future__ import annotations

import copy
import logging
import queue
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agent.decision_step import Observation, Transition, store_and_learn
from agent.dqn import DQN, TrainingDiverged
from agent.online_records import SAMPLE_RNG, EpisodeEnd, Recorder, Saved, log_episode
from agent.replay import NStepAccumulator, SplitReplayBuffer

log = logging.getLogger("agent.online")

DRAIN_TIMEOUT_S = 60.0
# The worker's Python work between torch kernels holds the GIL; a waiting frame thread gets it
# after at most this long (CPython's default is 5 ms, a whole frame budget).
SWITCH_INTERVAL_S = 0.0005
UPDATE_WINDOW = 1000  # gradient-step durations kept for /healthz


class Acting:
    """The network decisions are made with, with DQN's greedy rule."""

    greedy = DQN.greedy  # the same argmax (and NaN guard) as training's acting

    def __init__(self, online: torch.nn.Module, device: torch.device) -> None:
        self.online = online
        self.device = device


class InlineLearning:
    """Store and learn on the caller's thread, at once."""

    mode = "inline"

    def __init__(
        self,
        dqn: DQN,
        replay: SplitReplayBuffer,
        rng: np.random.Generator,
        report_error: Callable[[Exception], None],
        recorder: Recorder,
    ) -> None:
        self.dqn = dqn
        self.replay = replay
        self.sample_rng = rng
        self.learning = True  # False after the DQN diverged: keep driving, stop updating
        self.stopped: str | None = None  # why learning stopped
        self.report_error = report_error
        self.recorder = recorder
        self.update_ms: list[float] = []
        self.losses: list[float] = []  # the current episode's, moved into its EpisodeEnd
        self.nstep = NStepAccumulator(dqn.config.n_step, dqn.config.gamma)

    @property
    def rows(self) -> list[dict[str, Any]]:
        return self.recorder.rows

    @property
    def last_checkpoint(self) -> Path | None:
        return self.recorder.last_checkpoint

    @property
    def last_save_s(self) -> float | None:
        return self.recorder.last_save_s

    def counters(self) -> dict[str, int]:
        """The learning side's DQN step and update counts and replay size (for /healthz)."""
        return {"steps": self.dqn.steps, "updates": self.dqn.updates, "replay": len(self.replay)}

    @property
    def acting(self) -> Any:
        """Something with `greedy(obs) -> int`: here the DQN itself."""
        return self.dqn

    def greedy(self, obs: Observation) -> int:
        return int(self.acting.greedy(obs))

    def submit(self, transition: Transition) -> None:
        """Store the transition and learn when due (the loss goes to the episode's losses)."""
        self._learn(transition)

    def end_episode(self, end: EpisodeEnd) -> None:
        """The episode's row and checkpoint, after everything submitted before it."""
        self._record(end)

    def refresh(self) -> None:
        """Bring `acting` up to the newest weights (nothing to do inline)."""

    def drain(self) -> None:
        """Wait until every submitted transition and job is done (nothing to wait for)."""

    def close(self) -> None:
        self.drain()

    def queue_size(self) -> int:
        return 0

    # ---- the work itself (the worker's thread in BackgroundLearning) ----------------------
    def _learn(self, transition: Transition) -> None:
        updates = self.dqn.updates
        started = time.perf_counter()
        try:
            loss = store_and_learn(
                self.dqn, self.replay, self.sample_rng, transition, self.learning, self.nstep
            )
        except TrainingDiverged as error:
            self._stop(f"online learning stopped: {error}")
            return
        except Exception as error:
            self.report_error(error)
            return
        if self.dqn.updates != updates or loss is not None:
            self.update_ms.append((time.perf_counter() - started) * 1e3)
            del self.update_ms[:-UPDATE_WINDOW]
            self._published()
        if loss is not None:
            self.losses.append(loss)

    def _record(self, end: EpisodeEnd) -> None:
        self.nstep.clear()  # a lap cut short leaves no n-step sum pending
        end.episode.losses, self.losses = self.losses, []
        try:
            saved = self.recorder.record(end, self.dqn, self.replay, self._extra())
        except Exception as error:
            self.report_error(error)
            return
        self._saved(saved)

    def _stop(self, why: str) -> None:
        self.learning = False
        self.stopped = why
        log.error("%s; still driving greedily", why)

    def _saved(self, saved: Saved) -> None:
        if saved.error is not None:
            self.report_error(saved.error)
        log_episode(saved.row, saved.save_s)

    def _extra(self) -> dict[str, Any]:
        """The checkpoint's trainer-record additions (inline: none; the sampling Generator is
        the exploration one, saved as numpy_rng)."""
        return {}

    def _published(self) -> None:
        """New weights exist (BackgroundLearning publishes them for `acting`)."""


class BackgroundLearning(InlineLearning):
    """Store and learn in one worker thread; decisions act with a refreshed copy."""

    mode = "thread"

    def __init__(
        self,
        dqn: DQN,
        replay: SplitReplayBuffer,
        sample_rng: np.random.Generator,
        report_error: Callable[[Exception], None],
        recorder: Recorder,
    ) -> None:
        super().__init__(dqn, replay, sample_rng, report_error, recorder)
        self._acting = Acting(copy.deepcopy(dqn.online).requires_grad_(False), dqn.device)
        self._weights: tuple[int, dict[str, torch.Tensor]] | None = None
        self._version = 0
        self._loaded = 0
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        if sys.getswitchinterval() > SWITCH_INTERVAL_S:
            sys.setswitchinterval(SWITCH_INTERVAL_S)  # process-wide: see SWITCH_INTERVAL_S
        self._thread = threading.Thread(target=self._run, name="online-learning", daemon=True)
        self._thread.start()

    @property
    def acting(self) -> Any:
        return self._acting

    def submit(self, transition: Transition) -> None:
        self._queue.put(transition)

    def end_episode(self, end: EpisodeEnd) -> None:
        self._queue.put(end)

    def refresh(self) -> None:
        weights = self._weights  # one read: the worker replaces the tuple, never edits it
        if weights is not None and weights[0] != self._loaded:
            self._acting.online.load_state_dict(weights[1])
            self._loaded = weights[0]

    def drain(self) -> None:
        if not self._thread.is_alive():
            return
        done = threading.Event()
        self._queue.put(done.set)
        if not done.wait(DRAIN_TIMEOUT_S):
            log.error("online learning worker did not drain in %.0f s", DRAIN_TIMEOUT_S)

    def close(self) -> None:
        self.drain()
        self._queue.put(None)
        self._thread.join(DRAIN_TIMEOUT_S)

    def queue_size(self) -> int:
        return self._queue.qsize()

    def _extra(self) -> dict[str, Any]:
        return {SAMPLE_RNG: self.sample_rng.bit_generator.state}

    def _published(self) -> None:
        self._version += 1
        state = {k: v.detach().clone() for k, v in self.dqn.online.state_dict().items()}
        self._weights = (self._version, state)

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                if isinstance(item, EpisodeEnd):
                    self._record(item)
                elif callable(item):
                    item()  # drain's marker
                else:
                    self._learn(item)
            except Exception:  # never let the worker die: the queue would grow for ever
                log.exception("online learning worker error; it goes on")
