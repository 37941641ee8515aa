"""The learner process of online learning (agent/online_process.py is its frame side).

It owns the training side: the DQN's online and target nets, the optimizer, the replay and its
sampling Generator. It takes items from its inbox in the order the frame side sent them
(transitions, episode ends, drain markers) and does with them exactly what the worker thread
of agent/online_worker.py does (the same `InlineLearning` code), so an episode-end checkpoint
holds exactly the transitions of the frames before it. Everything it tells the frame side goes
through its outbox as plain data:

    ("learned", counters, update_ms | None, weights | None)   after each transition
    ("saved", row, checkpoint | None, save_s, counters)       after each episode end
    ("error", kind, traceback text)                           each error (the frame side counts)
    ("stopped", why)                                          learning stopped (diverged)
    ("drained", token)                                        everything before it is done
    ("priority", applied)                                     first: the CPU priority it runs at
    ("bye",)                                                  the inbox said stop

Its CPU priority (`ProcessStart.priority`): "idle" (the default) puts it under Linux's
SCHED_IDLE, so it takes only CPU time no frame wants: a gradient step can then never make the
simulator, the server or the bridge wait for a core (`serve_train_frame_ms` measures it), at the
price that a machine with no spare CPU at all starves learning (the frame side warns when the
inbox backs up). Without SCHED_IDLE (not Linux) it is the lowest nice value; "normal" keeps the
frame side's priority.

Weights go as numpy arrays (plain pickles; torch's own reducers would share memory through
file descriptors whose lifetime the sender must manage).
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agent import checkpoint
from agent.dqn import DQN, DQNConfig
from agent.online_records import SAMPLE_RNG, Recorder, Saved
from agent.online_worker import InlineLearning
from agent.replay import SplitReplayBuffer

Weights = dict[str, np.ndarray]
PARENT_POLL_S = 1.0  # how often an idle learner looks whether the frame side is still there
PRIORITIES = ("idle", "normal")
LOWEST_NICE = 19


def numpy_weights(net: torch.nn.Module) -> Weights:
    """A network's state as numpy copies (what crosses the pipe)."""
    return {k: v.detach().cpu().numpy().copy() for k, v in net.state_dict().items()}


@dataclass(frozen=True)
class ProcessStart:
    """What the learner process starts from (plain data: it is pickled to the child).

    checkpoint: the folder a resumed run continues (weights, optimizer, replay, counters);
    None: a fresh run from `online`/`target` (the frame side's initial weights, so an
    --model start is the same in every mode) with an empty replay."""

    config: DQNConfig
    device: str
    seed: int
    checkpoint: Path | None
    online: Weights | None
    target: Weights | None
    sample_state: dict[str, Any]
    rows: list[dict[str, Any]]
    described: dict[str, Any]
    paths: tuple[Path, Path, Path]
    replay_size: int
    torch_threads: int
    priority: str = "idle"

    @classmethod
    def of(
        cls,
        dqn: DQN,
        seed: int,
        found: Path | None,
        sample_rng: np.random.Generator,
        recorder: Recorder,
        replay_size: int,
        torch_threads: int,
        priority: str = "idle",
    ) -> ProcessStart:
        fresh = found is None
        return cls(
            config=dqn.config,
            device=str(dqn.device),
            seed=seed,
            checkpoint=found,
            online=numpy_weights(dqn.online) if fresh else None,
            target=numpy_weights(dqn.target) if fresh else None,
            sample_state=dict(sample_rng.bit_generator.state),
            rows=list(recorder.rows),
            described=recorder.described,
            paths=recorder.paths,
            replay_size=replay_size,
            torch_threads=torch_threads,
            priority=priority,
        )

    def build(self) -> tuple[DQN, SplitReplayBuffer, np.random.Generator]:
        """The DQN, replay and sampling Generator this start describes."""
        if self.checkpoint is not None:
            dqn, replay, _ = checkpoint.load(self.checkpoint, device=self.device)
        else:
            dqn = DQN(self.config, device=self.device, seed=self.seed)
            assert self.online is not None and self.target is not None
            for net, weights in ((dqn.online, self.online), (dqn.target, self.target)):
                net.load_state_dict({k: torch.from_numpy(v) for k, v in weights.items()})
            replay = SplitReplayBuffer(self.config.replay_capacity)
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = self.sample_state
        return dqn, replay, rng


class _ChildLearning(InlineLearning):
    """InlineLearning whose reports go to the outbox instead of the log."""

    mode = "process"

    def __init__(self, start: ProcessStart, outbox: Any) -> None:
        dqn, replay, rng = start.build()
        recorder = Recorder(start.rows, start.described, start.paths, start.checkpoint)
        super().__init__(dqn, replay, rng, self._send_error, recorder)
        self.outbox = outbox

    def learn(self, transition: Any) -> None:
        updates = self.dqn.updates
        self._learn(transition)
        changed = self.dqn.updates != updates
        self.outbox.put(
            (
                "learned",
                self.counters(),
                self.update_ms[-1] if changed and self.update_ms else None,
                numpy_weights(self.dqn.online) if changed else None,
            )
        )

    def _send_error(self, error: Exception) -> None:
        text = "".join(traceback.format_exception(error)).rstrip()
        self.outbox.put(("error", type(error).__name__, text))

    def _stop(self, why: str) -> None:
        self.learning = False
        self.stopped = why
        self.outbox.put(("stopped", why))

    def _saved(self, saved: Saved) -> None:
        if saved.error is not None:
            self._send_error(saved.error)
        where = str(saved.checkpoint) if saved.checkpoint is not None else None
        self.outbox.put(("saved", saved.row, where, saved.save_s, self.counters()))

    def _extra(self) -> dict[str, Any]:
        return {SAMPLE_RNG: self.sample_rng.bit_generator.state}


def lower_priority(priority: str) -> str:
    """Put this process (its threads to come included) at `priority`; returns what was applied:
    "idle" (SCHED_IDLE), "nice 19" where there is no SCHED_IDLE, or "normal"."""
    if priority not in PRIORITIES:
        raise ValueError(f"learner priority must be one of {', '.join(PRIORITIES)}")
    if priority == "normal":
        return "normal"
    if hasattr(os, "SCHED_IDLE"):
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        return "idle"
    if hasattr(os, "nice"):
        os.nice(LOWEST_NICE - os.nice(0))
        return f"nice {os.nice(0)}"
    return "normal"


def child_main(start: ProcessStart, inbox: Any, outbox: Any) -> None:
    """The learner process's loop: until the inbox says stop (None) or the parent is gone."""
    # The frame side decides when learning stops (after the queued work, its close()): a Ctrl-C
    # or a SIGTERM sent to the whole process group must not kill the learner before that.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    # First, while this is the only thread: threads started later inherit the policy.
    try:
        outbox.put(("priority", lower_priority(start.priority)))
    except (OSError, ValueError) as error:  # learn at the frame side's priority, and say so
        outbox.put(("error", type(error).__name__, f"learner priority not set: {error}"))
        outbox.put(("priority", "normal"))
    torch.set_num_threads(start.torch_threads)
    try:
        side = _ChildLearning(start, outbox)
    except Exception as error:  # cannot start: say why, then stop (the car drives greedily)
        outbox.put(("error", type(error).__name__, "".join(traceback.format_exception(error))))
        outbox.put(("stopped", f"the learner process could not start: {error}"))
        return
    parent = multiprocessing.parent_process()
    while True:
        try:
            item = inbox.get(timeout=PARENT_POLL_S)
        except queue.Empty:
            if parent is not None and not parent.is_alive():
                return  # the frame side was killed: no orphan learner
            continue
        if item is None:
            outbox.put(("bye",))
            return
        kind, value = item
        try:
            if kind == "t":
                side.learn(value)
            elif kind == "end":
                side.end_episode(value)
            elif kind == "drain":
                outbox.put(("drained", value))
        except Exception as error:  # never let the loop die: the frame side would stop learning
            side.report_error(error)
