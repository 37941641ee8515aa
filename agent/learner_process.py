"""The training run's learner in a child process: its gradient step runs beside the env step.

Why a process: the env is pure Python and holds the GIL, and torch takes the GIL back between
ops, so a learner thread beside it crawls (a 4 ms step took 700 ms). A spawned child has its
own interpreter and core.

What is shared and how:
- The online net's parameters live in shared memory (`share_memory_()`): the child's Adam
  writes them in place, the parent's `act` reads them. No lock: the parent reads only between
  `finish()` and the next `start()`, while the child waits for its next command (the pipe's
  send/receive orders the writes before the reads).
- A sampled batch, with its target-net values (computed by the parent, which owns the target
  net, beside the child's running update), goes through one of two preallocated shared
  buffers (`BatchBuffer`): the parent fills the one the child is not reading. Only small
  messages go through the pipe: ("update", slot, rows), ("pull",), ("stop",) down, the loss
  and the update counters back.
- The child owns Adam's state; `pull()` copies it back (as bytes, so the parent never aliases
  the child's tensors) for the parent's checkpoint.

Failures: the child reports any exception as one message and exits; the parent raises it as
`TrainingDiverged` (that is what it was) or `LearnerError`, in one line. The child exits when
the parent's end of the pipe closes (the parent died), is a daemon, and `close()` waits a
bounded time before terminating it. It runs with the parent's torch thread count and
determinism flags, so its steps have the bits the inline learner's would.
"""

from __future__ import annotations

import io
import signal
import time
from contextlib import suppress
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import torch
import torch.multiprocessing as mp

from agent.dqn import DQN, DQNConfig, TrainingDiverged
from agent.learner import LearnerError
from agent.network import ACTIONS
from agent.replay import FIELDS, Batch
from agent.state import GRID_SHAPE, vector_size

READY_TIMEOUT_S = 180.0  # the child imports torch: seconds on a loaded machine
REPLY_TIMEOUT_S = 300.0  # a gradient step takes milliseconds; this only bounds a hung child
JOIN_TIMEOUT_S = 5.0
LEARNER_COUNTERS = ("updates", "nonfinite_skipped", "consecutive_nonfinite")


class BatchBuffer:
    """One batch of up to `rows` transitions and their target-net values (rows, 3) in
    preallocated tensors (shared memory when `shared`), written in place, not pickled."""

    def __init__(self, rows: int, vector_size: int, shared: bool = False) -> None:
        shapes = {
            "grid": ((rows, *GRID_SHAPE), torch.float32),
            "vector": ((rows, vector_size), torch.float32),
            "action": ((rows,), torch.int64),
            "reward": ((rows,), torch.float32),
            "next_grid": ((rows, *GRID_SHAPE), torch.float32),
            "next_vector": ((rows, vector_size), torch.float32),
            "done": ((rows,), torch.float32),
        }
        self.tensors = [torch.zeros(shapes[name][0], dtype=shapes[name][1]) for name in FIELDS]
        self.next_target = torch.zeros((rows, ACTIONS), dtype=torch.float32)
        if shared:
            for tensor in (*self.tensors, self.next_target):
                tensor.share_memory_()

    def write(self, batch: Batch, next_target: torch.Tensor) -> int:
        """Copy `batch` and its target values in; returns its row count."""
        rows = len(batch.action)
        for tensor, name in zip(self.tensors, FIELDS, strict=True):
            tensor.numpy()[:rows] = getattr(batch, name)
        self.next_target[:rows] = next_target
        return rows

    def batch(self, rows: int) -> Batch:
        """The first `rows` rows as a Batch (views, no copy)."""
        return Batch(*(tensor.numpy()[:rows] for tensor in self.tensors))


@dataclass(frozen=True)
class Setup:
    """What the child needs at spawn: small (tensor handles, no tensor data), so that the
    spawn never blocks on a child that fails before reading it. Adam's state
    follows as the first message, once the child has said it is ready."""

    config: DQNConfig
    parameters: list[torch.Tensor]  # the online net's, in shared memory
    buffers: tuple[BatchBuffer, BatchBuffer]
    threads: int
    deterministic: bool


def _to_bytes(obj: Any) -> bytes:
    handle = io.BytesIO()
    torch.save(obj, handle)
    return handle.getvalue()


def _from_bytes(data: bytes) -> Any:
    return torch.load(io.BytesIO(data), weights_only=True)


class ProcessLearner:
    """The parent's side: commands to the child, replies back (agent/learner.py's Learner)."""

    def __init__(self, dqn: DQN) -> None:
        if dqn.device.type != "cpu":
            raise ValueError("the process learner runs on CPU")
        self.dqn = dqn
        dqn.online.share_memory()
        rows, width = dqn.config.batch_size, vector_size(dqn.config.state)
        self.buffers = (BatchBuffer(rows, width, True), BatchBuffer(rows, width, True))
        setup = Setup(
            config=dqn.config,
            parameters=[p.detach() for p in dqn.online.parameters()],
            buffers=self.buffers,
            threads=torch.get_num_threads(),
            deterministic=torch.are_deterministic_algorithms_enabled(),
        )
        context = mp.get_context("spawn")
        self.conn, child = context.Pipe()
        self.process = context.Process(
            target=serve, args=(child, setup), name="lanechange-learner", daemon=True
        )
        self.process.start()
        child.close()  # so the parent sees EOF when the child dies
        self._ready = False
        self._running: int | None = None  # the slot of the update the child is on
        self._loaded: tuple[int, int] | None = None  # (slot, rows) of the next update

    def load(self, batch: Batch) -> None:
        slot = 1 if self._running == 0 else 0  # never the buffer the child is reading
        rows = self.buffers[slot].write(batch, self.dqn.target_values(batch))
        self._loaded = (slot, rows)

    def start(self) -> None:
        if self._loaded is None:
            return
        if self._running is not None:
            raise RuntimeError("start() before the running update finished")
        slot, rows = self._loaded
        self._send(("update", slot, rows))
        self._running, self._loaded = slot, None

    def finish(self) -> float | None:
        if self._running is None:
            return None
        self._running = None
        _, loss, counters = self._receive("loss")
        self._count(counters)
        return loss

    def pull(self) -> None:
        self._send(("pull",))
        _, optimizer, counters = self._receive("state")
        self.dqn.load_optimizer_state(_from_bytes(optimizer))
        self._count(counters)

    def _count(self, counters: list[int]) -> None:
        for name, value in zip(LEARNER_COUNTERS, counters, strict=True):
            setattr(self.dqn, name, value)

    def close(self) -> None:
        """Stop the child: ask, wait a bounded time, then terminate and kill."""
        if self.process.is_alive():
            with suppress(OSError):
                self.conn.send(("stop",))
            self.process.join(JOIN_TIMEOUT_S)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(JOIN_TIMEOUT_S)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(JOIN_TIMEOUT_S)
        self.conn.close()

    def _send(self, message: tuple[Any, ...]) -> None:
        if not self._ready:
            self._receive("ready", READY_TIMEOUT_S)
            self._ready = True
            dqn = self.dqn
            self._send(("state", _to_bytes(dqn.optimizer.state_dict()), dqn.counters()))
        try:
            self.conn.send(message)
        except OSError as error:
            raise LearnerError(f"the learner process is gone ({self._exit()})") from error

    def _receive(self, kind: str, timeout_s: float = REPLY_TIMEOUT_S) -> tuple[Any, ...]:
        """The child's next message, which must be `kind`; its error re-raised here."""
        deadline = time.monotonic() + timeout_s
        while not self.conn.poll(0.5):  # returns as soon as a message is there
            if not self.process.is_alive():
                raise LearnerError(f"the learner process died ({self._exit()})")
            if time.monotonic() > deadline:
                raise LearnerError(f"the learner process gave no answer in {timeout_s:.0f} s")
        try:
            message: tuple[Any, ...] = self.conn.recv()
        except (EOFError, OSError) as error:
            raise LearnerError(f"the learner process died ({self._exit()})") from error
        if message[0] == "error":
            _, name, text = message
            if name == TrainingDiverged.__name__:
                raise TrainingDiverged(text)
            raise LearnerError(f"the learner process failed: {name}: {text}")
        if message[0] != kind:
            raise LearnerError(f"the learner process answered {message[0]!r}, not {kind!r}")
        return message

    def _exit(self) -> str:
        self.process.join(JOIN_TIMEOUT_S)
        return f"exit code {self.process.exitcode}"


def _learner(setup: Setup, conn: Connection) -> DQN:
    """The child's DQN: the shared online parameters, then the parent's Adam state and
    counters from the first message (its own target net is never used)."""
    torch.set_num_threads(setup.threads)
    torch.use_deterministic_algorithms(setup.deterministic)
    dqn = DQN(setup.config, device="cpu")
    for parameter, shared in zip(dqn.online.parameters(), setup.parameters, strict=True):
        parameter.data = shared  # Adam (built on these Parameters) now writes shared memory
    conn.send(("ready",))
    command, optimizer, counters = conn.recv()
    if command != "state":
        raise ValueError(f"the learner expected its state first, got {command!r}")
    dqn.load_optimizer_state(_from_bytes(optimizer))
    dqn.set_counters(counters)
    return dqn


def serve(conn: Connection, setup: Setup) -> None:
    """The child: answer the parent's commands until "stop", EOF (the parent died) or an
    error (reported to the parent in one message, then exit)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        dqn = _learner(setup, conn)
        while True:
            try:
                message = conn.recv()
            except EOFError:
                return
            command = message[0]
            if command == "update":
                buffer, rows = setup.buffers[message[1]], message[2]
                loss = dqn.update(buffer.batch(rows), buffer.next_target[:rows])
                conn.send(("loss", loss, [getattr(dqn, name) for name in LEARNER_COUNTERS]))
            elif command == "pull":
                optimizer = _to_bytes(dqn.optimizer.state_dict())
                counters = [getattr(dqn, name) for name in LEARNER_COUNTERS]
                conn.send(("state", optimizer, counters))
            elif command == "stop":
                return
            else:
                raise ValueError(f"unknown learner command {command!r}")
    except BaseException as error:  # every failure goes to the parent, in one message
        text = str(error).splitlines()[0] if str(error) else ""
        with suppress(OSError):
            conn.send(("error", type(error).__name__, text))
    finally:
        conn.close()
