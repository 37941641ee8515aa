"""Where a `serve --train` frame's time goes, and the floor this machine's scheduler sets.

`serve_frame_breakdown_ms`: the `serve_train_frame_ms` setting (lanechange/benchmarks/
serve_train_bench.py: a lock-step client process against `serve --train`'s composition, learning
in the learner process from decision 8 on), with timestamps on both sides of the socket. The
client and the server read the same clock (`time.perf_counter`, CLOCK_MONOTONIC on Linux, one
clock for all processes), so each round trip splits into stages that partition it:
- to_server: from the client's first fragment sent to the server's ASGI `receive()` returning
  the whole message (client websocket framing, loopback, uvicorn's parsing, the loop waking);
- decode: the frame's JSON decoding and pydantic validation (`bridge.frames.decode_frame`);
- controller: the controller's `on_telemetry` (planner observe and plan, the learner's per-frame
  accounting and, at decisions, its decision step: refresh, act, hand the transition over);
- encode: the control's JSON encoding (inside the session, after the controller);
- session_other: the rest of the session's work (counters, the ops monitor's wrapper);
- send: the server's `send()` of the reply;
- back: from the server's send returned to the client holding the reply (negative when the
  client ran before the server's send returned: it overlaps).
Inside the controller (timed on the instances, for the run only): observe, plan, and at
decisions decide (the learner's decision step). Each stage has p50, p99 and its mean share of the
round trip; `slowest_1pct` gives the stages' means over the slowest 1 % of round trips (what
makes the p99); `decision_frames` how many frames carried a decision.

`sched_floor_ms`: two processes of plain Python in lock-step over a pipe, 0.5 ms of busy work
each way (about the server's and the client's work per frame), no websocket, torch or planner:
the p50 and p99 that this machine's load alone gives a lock-step round trip. On a busy shared
machine its p99 is several ms, and no server code can go below it. `sched_floor_bridge_ms`: the
same with 0.05 ms each way (about `bridge_rtt_ms`'s own work), the floor under that figure.

Run alone: `python -m lanechange.benchmarks.serve_breakdown_bench [--quick]`.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lanechange.benchmarks.serve_train_bench import LEARNING_STARTS, client_stamps, run_client

_MODULE = "lanechange.benchmarks.serve_breakdown_bench"
STAGES = ("to_server", "decode", "controller", "encode", "session_other", "send", "back")
INNER = ("observe", "plan", "decide")
FLOOR_WORK_MS = 0.5  # about a serve --train frame's work on either side
BRIDGE_FLOOR_WORK_MS = 0.05  # about the fixed-controller bridge's own work (bridge_work_ms)


def _quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


# ---- the server side's stamps ---------------------------------------------------------------
class _Stamps:
    """Per message: when receive() returned, the session's work, and when send() returned."""

    def __init__(self) -> None:
        self.frames: list[dict[str, float]] = []
        self.current: dict[str, float] = {}

    def add(self, stage: str, ms: float) -> None:
        self.current[stage] = self.current.get(stage, 0.0) + ms


def _timed(stamps: _Stamps, stage: str, call: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        started = time.perf_counter()
        try:
            return call(*args, **kwargs)
        finally:
            stamps.add(stage, (time.perf_counter() - started) * 1e3)

    return wrapper


class _StampedApp:
    """Wraps the ASGI app: stamps the websocket's receive() and send() of each message."""

    def __init__(self, app: Any, stamps: _Stamps) -> None:
        self.app = app
        self.stamps = stamps

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "websocket":
            await self.app(scope, receive, send)
            return
        stamps = self.stamps

        async def stamped_receive() -> Any:
            message = await receive()
            if message["type"] == "websocket.receive":
                stamps.current = {"received": time.perf_counter()}
            return message

        async def stamped_send(message: Any) -> None:
            if message["type"] == "websocket.send" and "received" in stamps.current:
                stamps.current["work_done"] = time.perf_counter()
                await send(message)
                stamps.current["sent"] = time.perf_counter()
                stamps.frames.append(stamps.current)
                stamps.current = {}
                return
            await send(message)

        await self.app(scope, stamped_receive, stamped_send)


def _instrument(learner: Any, stamps: _Stamps) -> Callable[[], Any]:
    """A controller factory whose controllers time their stages into `stamps`."""
    from bridge import protocol

    protocol_decode, protocol_encode = protocol.decode_frame, protocol.encode_control
    protocol.decode_frame = _timed(stamps, "decode", protocol_decode)  # type: ignore[assignment]
    protocol.encode_control = _timed(stamps, "encode", protocol_encode)  # type: ignore[assignment]
    decide = learner._decide
    learner._decide = _timed(stamps, "decide", decide)

    def factory() -> Any:
        controller = learner.controller_factory()
        inner = controller.inner
        inner.observe = _timed(stamps, "observe", inner.observe)
        inner.plan = _timed(stamps, "plan", inner.plan)
        controller.on_telemetry = _timed(stamps, "controller", controller.on_telemetry)
        return controller

    def restore() -> None:
        protocol.decode_frame, protocol.encode_control = protocol_decode, protocol_encode

    factory.restore = restore  # type: ignore[attr-defined]
    return factory


def _breakdown(frames: int) -> dict[str, Any]:
    from agent.dqn import DQNConfig
    from agent.online import OnlineConfig, OnlineLearner
    from bridge.ops import OpsMonitor
    from bridge.server import BackgroundServer
    from bridge.settings import BridgeSettings

    for name in ("agent.online", "bridge", "planner"):
        logging.getLogger(name).setLevel(logging.WARNING)
    stamps = _Stamps()
    with tempfile.TemporaryDirectory() as folder:
        learner = OnlineLearner(
            OnlineConfig(
                out=Path(folder),
                torch_threads=1,
                learn_in="process",
                dqn=DQNConfig(learning_starts=LEARNING_STARTS),
            )
        )
        factory = _instrument(learner, stamps)
        try:
            ops = OpsMonitor(summary_every_s=None)
            server = BackgroundServer(BridgeSettings(port=0), ops.wrap(factory))
            server.app = _StampedApp(server.app, stamps)  # type: ignore[assignment]
            with server:
                done = run_client(_MODULE, server.sim_url, frames)
            updates = learner.learning_side.counters()["updates"]
        finally:
            factory.restore()  # type: ignore[attr-defined]
            learner.close()
    if done.returncode != 0:
        raise RuntimeError(f"serve breakdown client failed: {done.stderr.strip()[-300:]}")
    client = json.loads(done.stdout)
    server_side = stamps.frames[-len(client) :]
    rows = [_row(start, end, mark) for (start, end), mark in zip(client, server_side, strict=True)]
    return _summary(rows, updates)


def _row(start: float, end: float, mark: dict[str, float]) -> dict[str, float]:
    """One round trip's stages (ms) from the client's send and reply times and the server's
    stamps (perf_counter seconds) and stage sums (ms); the STAGES add up to `rtt`."""
    controller = mark.get("controller", 0.0)
    session = (mark["work_done"] - mark["received"]) * 1e3
    decode, encode = mark.get("decode", 0.0), mark.get("encode", 0.0)
    row = {
        "rtt": (end - start) * 1e3,
        "to_server": (mark["received"] - start) * 1e3,
        "decode": decode,
        "controller": controller,
        "encode": encode,
        "session_other": session - decode - controller - encode,
        "send": (mark["sent"] - mark["work_done"]) * 1e3,
        "back": (end - mark["sent"]) * 1e3,
    }
    row.update({stage: mark.get(stage, 0.0) for stage in INNER})
    return row


def _summary(rows: list[dict[str, float]], updates: int) -> dict[str, Any]:
    mean_rtt = sum(r["rtt"] for r in rows) / len(rows)
    slowest = sorted(rows, key=lambda r: -r["rtt"])[: max(1, len(rows) // 100)]
    figures: dict[str, Any] = {
        "rtt": {
            "p50": round(_quantile([r["rtt"] for r in rows], 0.5), 4),
            "p99": round(_quantile([r["rtt"] for r in rows], 0.99), 4),
        },
    }
    for stage in (*STAGES, *INNER):
        values = [r[stage] for r in rows]
        ran = [v for v in values if v > 0.0] if stage == "decide" else values
        figures[stage] = {
            "p50": round(_quantile(ran, 0.5), 4) if ran else None,
            "p99": round(_quantile(ran, 0.99), 4) if ran else None,
            "share": round(sum(values) / len(rows) / mean_rtt, 3),
        }
    figures["slowest_1pct"] = {
        stage: round(sum(r[stage] for r in slowest) / len(slowest), 3)
        for stage in ("rtt", *STAGES, *INNER)
    }
    figures["decision_frames"] = sum(1 for r in rows if r["decide"] > 0.0)
    figures["updates"] = updates
    figures["n"] = len(rows)
    return figures


# ---- the scheduler's floor ------------------------------------------------------------------
def _spin(ms: float) -> None:
    end = time.perf_counter() + ms / 1e3
    while time.perf_counter() < end:
        pass


def _floor(frames: int, work_ms: float = FLOOR_WORK_MS) -> dict[str, Any]:
    """A lock-step round trip over a pipe, `work_ms` of busy work on each side."""
    to_child, from_parent = os.pipe()
    to_parent, from_child = os.pipe()
    child = subprocess.Popen(
        [
            sys.executable,
            "-m",
            _MODULE,
            "--echo",
            str(to_child),
            str(from_child),
            str(frames),
            str(work_ms),
        ],
        pass_fds=(to_child, from_child),
    )
    os.close(to_child)
    os.close(from_child)
    samples = []
    try:
        for _ in range(frames):
            _spin(work_ms)  # the client's own work, between frames
            start = time.perf_counter()
            os.write(from_parent, b"f")
            os.read(to_parent, 1)
            samples.append((time.perf_counter() - start) * 1e3)
    finally:
        os.close(from_parent)
        os.close(to_parent)
        child.wait(30)
    return {
        "p50": round(_quantile(samples, 0.5), 4),
        "p99": round(_quantile(samples, 0.99), 4),
        "work_ms": work_ms,
        "n": len(samples),
    }


def _echo(read_fd: int, write_fd: int, frames: int, work_ms: float) -> None:
    for _ in range(frames):
        if not os.read(read_fd, 1):
            return
        _spin(work_ms)
        os.write(write_fd, b"c")


def run(quick: bool) -> dict[str, Any]:
    frames = 1500 if quick else 5000
    return {
        "serve_frame_breakdown_ms": _breakdown(frames),
        "sched_floor_ms": _floor(frames),
        "sched_floor_bridge_ms": _floor(frames, BRIDGE_FLOOR_WORK_MS),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--client":
        print(json.dumps(asyncio.run(client_stamps(sys.argv[2], int(sys.argv[3])))))
    elif len(sys.argv) == 6 and sys.argv[1] == "--echo":
        _echo(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5]))
    else:
        print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
