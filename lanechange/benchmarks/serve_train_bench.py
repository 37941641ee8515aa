"""`serve_train_frame_ms`: frame round trips of a lock-step simulator against `serve --train`
while the DQN learns.

The server is `lanechange serve --train`'s composition (OnlineLearner with torch threads 1 and
learning in a learner process, behind the ops monitor) in a `BackgroundServer`; the client is
a separate process (it must not share the server's GIL): a mock simulator world that sends each
telemetry frame in 1016-byte fragments, waits for the control, applies it and advances 1 tick
(lock-step, as the real simulator at 50 frames a second). Learning starts after 8 decisions
(the default waits for 200, too long for a benchmark), one gradient step per decision after.
Round trips are timed from the first fragment sent to the control received, after a warm-up of
20 simulated seconds (so the gradient steps are running); `updates` says how many gradient steps
the server took (`queued`: transitions still waiting for the learner when the client stopped).
The learner process runs at `serve --train`'s default priority, idle (SCHED_IDLE);
`serve_train_frame_ms_normal` is the same at normal priority (round seven's `serve --train`).
For comparison, `serve_train_frame_ms_thread` learns in a worker thread of the server (the
previous `serve --train`) and `serve_train_frame_ms_inline` on the event loop (the first one);
`serve_train_frame_ms_no_updates` is the process mode with no gradient step at all (learning
never starts): the floor that learning adds to, on this machine at this load.

Run alone: `python -m lanechange.benchmarks.serve_train_bench [--quick]`.
"""

from __future__ import annotations

import asyncio
import json
import logging
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

WARMUP_FRAMES = 1000  # 20 s of simulated time at 1 tick a frame
LEARNING_STARTS = 8
NEVER = 10**9  # learning_starts of the baseline: transitions go to the learner, no updates
_MODULE = "lanechange.benchmarks.serve_train_bench"


def _percentiles(samples_ms: list[float]) -> dict[str, Any]:
    ordered = sorted(samples_ms)
    at = lambda q: ordered[min(len(ordered) - 1, int(q * len(ordered)))]  # noqa: E731
    return {
        "p50": round(at(0.5), 4),
        "p99": round(at(0.99), 4),
        "max": round(ordered[-1], 4),
        "n": len(ordered),
    }


async def client_stamps(url: str, frames: int) -> list[tuple[float, float]]:
    """The lock-step client: (sent, answered) perf_counter stamps of each frame after the
    warm-up (serve_breakdown_bench reads the stamps against the server's)."""
    from websockets.asyncio.client import connect

    from mock_sim.api import MockSim
    from mock_sim.wire import Action, fragments, parse_server_message

    sim = MockSim(None, "udacity", 0)
    stamps: list[tuple[float, float]] = []
    async with connect(
        url, compression=None, user_agent_header="websocket-sharp/1.0", max_size=None
    ) as ws:
        for i in range(WARMUP_FRAMES + frames):
            parts = fragments(sim.telemetry_frame())
            start = time.perf_counter()
            await ws.send(iter(parts))
            reply = await ws.recv()
            end = time.perf_counter()
            frame = parse_server_message(reply)
            if frame.action is not Action.CONTROL:
                raise RuntimeError(f"unexpected reply {str(reply)[:60]!r}")
            sim.apply_control(frame.next_x, frame.next_y)
            sim.advance(1)
            if i >= WARMUP_FRAMES:
                stamps.append((start, end))
    return stamps


async def _client(url: str, frames: int) -> list[float]:
    """Each frame's round trip, ms."""
    return [(end - start) * 1e3 for start, end in await client_stamps(url, frames)]


def run_client(module: str, url: str, frames: int) -> subprocess.CompletedProcess[str]:
    """`module`'s lock-step client (`python -m module --client URL FRAMES`), in its own process
    so that it does not share the server's GIL; its output is captured."""
    return subprocess.run(
        [sys.executable, "-m", module, "--client", url, str(frames)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def _measure(
    frames: int, learn_in: str, learning_starts: int = LEARNING_STARTS, priority: str = "idle"
) -> dict[str, Any]:
    from agent.dqn import DQNConfig
    from agent.online import OnlineConfig, OnlineLearner
    from bridge.ops import OpsMonitor
    from bridge.server import BackgroundServer
    from bridge.settings import BridgeSettings

    for name in ("agent.online", "bridge", "planner"):
        logging.getLogger(name).setLevel(logging.WARNING)
    with tempfile.TemporaryDirectory() as folder:
        learner = OnlineLearner(
            OnlineConfig(
                out=Path(folder),
                torch_threads=1,
                learn_in=learn_in,  # type: ignore[arg-type]
                learner_priority=priority,  # type: ignore[arg-type]
                dqn=DQNConfig(learning_starts=learning_starts),
            )
        )
        ops = OpsMonitor(summary_every_s=None)
        try:
            with BackgroundServer(
                BridgeSettings(port=0),
                ops.wrap(learner.controller_factory),
                health_extras=[ops.health, learner.health],
            ) as server:
                done = run_client(_MODULE, server.sim_url, frames)
                health = server.app.health()
                learning = health.get("learning", {})
        finally:
            learner.close()
    if done.returncode != 0:
        raise RuntimeError(f"serve_train client failed: {done.stderr.strip()[-300:]}")
    result = _percentiles(json.loads(done.stdout))
    result["updates"] = learning.get("updates")
    result["queued"] = learning.get("queued")
    result["update_ms_p50"] = learning.get("update_ms_p50")
    result["learner_priority"] = learning.get("learner_priority")
    result["server_frame_latency_p99_ms"] = health.get("frame_latency_p99_ms")
    return result


def run(quick: bool) -> dict[str, Any]:
    frames = 1500 if quick else 5000
    figures: dict[str, Any] = {
        "serve_train_setting": (
            f"lock-step, 1 tick a frame, udacity traffic, generated map, learning from "
            f"decision {LEARNING_STARTS}, {WARMUP_FRAMES} warm-up frames"
        ),
        "serve_train_frame_ms": _measure(frames, "process"),
    }
    figures["serve_train_frame_ms_normal"] = _measure(frames, "process", priority="normal")
    figures["serve_train_frame_ms_thread"] = _measure(frames, "thread")
    figures["serve_train_frame_ms_inline"] = _measure(frames, "inline")
    figures["serve_train_frame_ms_no_updates"] = _measure(frames, "process", NEVER)
    return figures


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--client":
        print(json.dumps(asyncio.run(_client(sys.argv[2], int(sys.argv[3])))))
    else:
        print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
