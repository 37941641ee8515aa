"""Online learning in a learner process (what `serve --train` uses): the frame side.

`ProcessLearning` has the interface of agent/online_worker.py's sides, but "store and learn"
and the episode-end records run in a child process (agent/online_child.py), so neither a
gradient step nor the GIL it holds between torch kernels ever delays a frame:

- transitions and episode ends go to the child in order through a multiprocessing queue
  (`put` only appends to a buffer; a feeder thread writes the pipe), so a frame never waits;
- the child publishes new weights after each gradient step; a receiver thread here keeps the
  newest, and `refresh()` (between frames, at decisions) loads them into `acting`, a copy of
  the online net; the child's counters, rows, checkpoint path and save time come back the same
  way for /healthz;
- an error in the child is reported once per kind (by OnlineLearner) and learning goes on; if
  the child dies, learning stops (one error line; /healthz says so) and the car keeps driving
  greedily with the last weights it received;
- `close()` drains, asks the child to stop and joins it with a timeout (then terminates it).

The child is started with the "forkserver" method (never fork: the parent runs threads and
torch); the fork server preloads the child's modules, so a second learner starts fast. As with
any spawned child, a script that creates a learner must guard its entry point with
`if __name__ == "__main__":` (the child imports the parent's main module). The child ignores
SIGINT and SIGTERM (a Ctrl-C reaches the whole process group): this side stops it, after the
queued work; it also stops when this process is gone. By default it runs under SCHED_IDLE
(agent/online_child.py `lower_priority`): it learns on the CPU time the frames leave, so its
gradient steps never take a core from them. On a machine with no spare CPU it then falls
behind: when more than BEHIND_ITEMS items wait for it, one warning says so (and how to give it
normal priority).
"""

from __future__ import annotations

import copy
import itertools
import logging
import multiprocessing
import queue
import threading
import time
from pathlib import Path
from typing import Any

import torch

from agent.decision_step import Observation, Transition
from agent.dqn import DQN
from agent.online_child import ProcessStart, Weights, child_main
from agent.online_records import EpisodeEnd, log_episode
from agent.online_worker import DRAIN_TIMEOUT_S, UPDATE_WINDOW, Acting

__all__ = ["ProcessLearning", "ProcessStart", "RemoteError"]

log = logging.getLogger("agent.online")

# Never fork (the parent runs threads and torch); forkserver where the platform has it.
START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
POLL_S = 0.2  # how often the receiver looks whether the child is still alive
BEHIND_ITEMS = 200  # a learner this many items behind is starved of CPU (about 5 min at 1 tick)
JOIN_TIMEOUT_S = 10.0


class RemoteError(Exception):
    """An error in the learner process: its kind (the exception's class name) and traceback."""

    def __init__(self, kind: str, details: str) -> None:
        super().__init__(f"{kind} in the learner process")
        self.kind = kind
        self.details = details


def _context() -> Any:
    context = multiprocessing.get_context(START_METHOD)
    context.set_forkserver_preload(["agent.online_child"])
    return context


class ProcessLearning:
    """Store and learn in a learner process; decisions act with a refreshed copy."""

    mode = "process"

    def __init__(self, start: ProcessStart, dqn: DQN, report_error: Any) -> None:
        self.report_error = report_error
        self.learning = True
        self.stopped: str | None = None
        self.update_ms: list[float] = []
        self.rows: list[dict[str, Any]] = list(start.rows)
        self.last_checkpoint: Path | None = start.checkpoint
        self.last_save_s: float | None = None
        self._counters = {"steps": dqn.steps, "updates": dqn.updates, "replay": start.replay_size}
        self._acting = Acting(copy.deepcopy(dqn.online).requires_grad_(False), dqn.device)
        self._acting_state = self._acting.online.state_dict()  # shares the acting net's storage
        self._weights: tuple[int, Weights] | None = None
        self._version = 0
        self._loaded = 0
        self._sent = 0  # items handed to the child, and those it has done
        self._done = 0
        self._tokens = itertools.count(1)
        self._drains: dict[int, threading.Event] = {}
        self._closing = False
        self._closed = False
        self.priority = "starting"  # what the child applied, once it says
        self._warned_behind = False
        context = _context()
        self._inbox = context.Queue()
        self._outbox = context.Queue()
        self._process = context.Process(
            target=child_main,
            args=(start, self._inbox, self._outbox),
            name="online-learner",
            daemon=True,  # never outlives this process
        )
        self._process.start()
        self._receiver = threading.Thread(
            target=self._receive, name="online-learner-receiver", daemon=True
        )
        self._receiver.start()

    # ---- the frame side's interface ---------------------------------------------------------
    @property
    def acting(self) -> Any:
        return self._acting

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def greedy(self, obs: Observation) -> int:
        return int(self.acting.greedy(obs))

    def submit(self, transition: Transition) -> None:
        self._send("t", transition)

    def end_episode(self, end: EpisodeEnd) -> None:
        self._send("end", end)

    def refresh(self) -> None:
        weights = self._weights  # one read: the receiver replaces the tuple, never edits it
        if weights is not None and weights[0] != self._loaded:
            # Copied into the acting net's own tensors: the same values as load_state_dict,
            # without its per-call checks and hooks (a tenth of the time, on a decision frame).
            with torch.no_grad():
                for name, tensor in self._acting_state.items():
                    tensor.copy_(torch.from_numpy(weights[1][name]))
            self._loaded = weights[0]

    def counters(self) -> dict[str, int]:
        return dict(self._counters)

    @property
    def published(self) -> Weights | None:
        """The newest weights received from the child (None before its first update)."""
        weights = self._weights
        return weights[1] if weights is not None else None

    def queue_size(self) -> int:
        return max(self._sent - self._done, 0)

    def drain(self) -> None:
        """Wait until the child has done everything sent so far and its reports are in."""
        if not self._alive():
            return
        token = next(self._tokens)
        done = self._drains[token] = threading.Event()
        self._inbox.put(("drain", token))
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        while not done.wait(POLL_S):
            if not self._alive():
                return
            if time.monotonic() > deadline:
                log.error("online learner process did not drain in %.0f s", DRAIN_TIMEOUT_S)
                return
        self._drains.pop(token, None)

    def close(self) -> None:
        """Drain, stop the child (terminate it if it does not stop in time), join."""
        if self._closed:
            return
        self.drain()
        self._closing = True
        exited_cleanly = False
        if self._process.is_alive():
            self._inbox.put(None)
            self._process.join(JOIN_TIMEOUT_S)
            exited_cleanly = self._process.exitcode == 0
        if self._process.is_alive():
            log.error("online learner process did not stop in %.0f s; ending it", JOIN_TIMEOUT_S)
            self._process.terminate()
            self._process.join(JOIN_TIMEOUT_S)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(JOIN_TIMEOUT_S)
        self._receiver.join(JOIN_TIMEOUT_S)
        if not exited_cleanly:
            self._inbox.cancel_join_thread()  # unread items: do not block at exit on them
        self._inbox.close()
        self._outbox.close()
        self._process.close()
        self._closed = True

    # ---- plumbing ------------------------------------------------------------------------------
    def _alive(self) -> bool:
        """The child can take items (after a divergence it still stores transitions)."""
        return not self._closed and not self._closing and self._process.is_alive()

    def _send(self, kind: str, value: Any) -> None:
        if not self._alive():
            return  # the child is gone: nothing would read it (the car drives greedily)
        self._sent += 1
        self._inbox.put((kind, value))
        if not self._warned_behind and self._sent - self._done > BEHIND_ITEMS:
            self._warned_behind = True
            advice = (
                "it learns only on spare CPU: give it more (--learner-priority normal) or "
                "put less load beside it"
                if self.priority != "normal"
                else "put less load beside it"
            )
            log.warning(
                "the learner process is %d items behind at priority %s; %s",
                self._sent - self._done,
                self.priority,
                advice,
            )

    def _receive(self) -> None:
        """The receiver thread: handle the child's reports until it says bye or dies."""
        while True:
            try:
                message = self._outbox.get(timeout=POLL_S)
            except queue.Empty:
                if self._process.is_alive():
                    continue
                self._died()
                return
            except (EOFError, OSError, ValueError):
                self._died()
                return
            if message[0] == "bye":
                return
            try:
                self._handle(message)
            except Exception as error:  # a malformed report must not end the receiver
                self.report_error(error)

    def _handle(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "learned":
            _, counters, update_ms, weights = message
            self._counters = counters
            self._done += 1
            if update_ms is not None:
                self.update_ms.append(update_ms)
                del self.update_ms[:-UPDATE_WINDOW]
            if weights is not None:
                self._version += 1
                self._weights = (self._version, weights)
        elif kind == "saved":
            _, row, where, save_s, counters = message
            self.rows.append(row)
            self.last_checkpoint = Path(where) if where is not None else self.last_checkpoint
            self.last_save_s = save_s
            self._counters = counters
            self._done += 1
            log_episode(row, save_s)
        elif kind == "error":
            self.report_error(RemoteError(message[1], message[2]))
        elif kind == "stopped":
            self.learning = False
            self.stopped = message[1]
            log.error("%s; still driving greedily", message[1])
        elif kind == "priority":
            self.priority = message[1]
        elif kind == "drained":
            event = self._drains.get(message[1])
            if event is not None:
                event.set()

    def _died(self) -> None:
        if self._closing:
            return
        code = self._process.exitcode
        self.learning = False
        if self.stopped is None:
            self.stopped = f"the learner process died (exit code {code})"
        log.error(
            "online learning stopped: the learner process died (exit code %s); "
            "the car keeps driving greedily with the last weights",
            code,
        )
        for event in list(self._drains.values()):
            event.set()
