"""Bridge figures: the session's own work per frame, the loopback round trip, bad-frame throughput.

The controller is a fixed one (`"controller": "fixed"`), so the figures measure the bridge, not a
planner. `bridge_work_ms` times `BridgeSession.receive_text` alone (decode + validate + encode, no
socket). `bridge_rtt_ms` is one simulator-like client in a separate process (so it does not share
the server's GIL) sending realistic telemetry in 1016-byte fragments in lock-step over loopback to
a `BackgroundServer`; it includes both websocket stacks. `malformed_frames_per_s` runs the
RELIABILITY.md §4 corpus through a session.

Run alone: `python -m lanechange.benchmarks.bridge_bench [--quick]`.
"""

from __future__ import annotations

import asyncio
import json
import logging
import statistics
import subprocess
import sys
import time
from typing import Any

from bridge.protocol import BridgeSession
from bridge.reasonlog import ReasonLog
from bridge.samples import MALFORMED_FRAMES, NULL_FRAME, telemetry_frame
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from planner.messages import Control, Telemetry

FRAGMENT = 1016
_PATH = tuple(1000.0 + 0.44 * i for i in range(50))
_FIXED = Control(next_x=_PATH, next_y=tuple(1130.0 + 0.01 * i for i in range(50)))


class FixedController:
    """Answers every frame with the same 50-point path: measures the bridge, not a planner."""

    def on_telemetry(self, telemetry: Telemetry) -> Control:
        return _FIXED


def _percentiles(samples_ms: list[float]) -> dict[str, float]:
    ordered = sorted(samples_ms)
    at = lambda q: ordered[min(len(ordered) - 1, int(q * len(ordered)))]  # noqa: E731
    return {
        "p50": round(statistics.median(ordered), 4),
        "p99": round(at(0.99), 4),
        "max": round(ordered[-1], 4),
        "n": len(ordered),
    }


def _quiet_session() -> BridgeSession:
    logger = logging.getLogger("bridge.bench")
    logger.propagate = False
    logger.addHandler(logging.NullHandler())
    return BridgeSession(FixedController(), reason_log=ReasonLog(logger))


def _work(frames: int) -> dict[str, Any]:
    session = _quiet_session()
    data = [telemetry_frame(path_points=47 - (i % 3)) for i in range(16)]
    for text in data:  # warm up
        session.receive_text(text)
    data_ms, null_ms = [], []
    clock = time.perf_counter
    for i in range(frames):
        text = data[i % len(data)]
        start = clock()
        session.receive_text(text)
        data_ms.append((clock() - start) * 1e3)
        start = clock()
        session.receive_text(NULL_FRAME)
        null_ms.append((clock() - start) * 1e3)
    return {"data": _percentiles(data_ms), "null": _percentiles(null_ms)}


def _validate_us(rounds: int) -> dict[str, float]:
    """`Telemetry.model_validate` alone on a decoded frame (the wire-edge schema's cost)."""
    obj = json.loads(telemetry_frame(path_points=47)[2:])[1]
    samples = []
    for _ in range(rounds):
        start = time.perf_counter()
        Telemetry.model_validate(obj)
        samples.append((time.perf_counter() - start) * 1e6)
    figures = _percentiles(samples)
    return {"p50": figures["p50"], "p99": figures["p99"], "n": figures["n"]}


def _malformed_per_s(seconds: float) -> float:
    session = _quiet_session()
    frames = [text for _, text, _ in MALFORMED_FRAMES]
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for text in frames:
            session.receive_text(text)
        count += len(frames)
    return count / (time.perf_counter() - start)


async def _client(url: str, frames: int) -> list[float]:
    from websockets.asyncio.client import connect

    text = telemetry_frame(path_points=47)
    parts = [text[i : i + FRAGMENT] for i in range(0, len(text), FRAGMENT)]
    samples: list[float] = []
    async with connect(url, compression=None, user_agent_header="websocket-sharp/1.0") as ws:
        for i in range(frames + 50):
            start = time.perf_counter()
            await ws.send(iter(parts))
            reply = await ws.recv()
            elapsed = (time.perf_counter() - start) * 1e3
            if not str(reply).startswith('42["control"'):
                raise RuntimeError(f"unexpected reply {str(reply)[:60]!r}")
            if i >= 50:  # warm-up excluded
                samples.append(elapsed)
    return samples


def _rtt(frames: int) -> dict[str, Any]:
    with BackgroundServer(BridgeSettings(port=0), FixedController) as server:
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "lanechange.benchmarks.bridge_bench",
                "--client",
                server.sim_url,
                str(frames),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        if done.returncode != 0:
            raise RuntimeError(f"bench client failed: {done.stderr.strip()[-300:]}")
        totals = server.app.totals()
    samples = json.loads(done.stdout)
    result = _percentiles(samples)
    result["frame_bytes"] = len(telemetry_frame(path_points=47))
    result["server_frames_answered"] = totals.frames_answered
    return result


def run(quick: bool) -> dict[str, Any]:
    work_frames, rtt_frames, malformed_s = (1000, 300, 0.5) if quick else (10_000, 3000, 3.0)
    work = _work(work_frames)
    return {
        "bridge_controller": "fixed",  # a constant 50-point path: the bridge alone is measured
        "bridge_frame": {"telemetry_path_points": 47, "control_points": len(_PATH)},
        "bridge_work_ms": work["data"],
        "bridge_null_work_ms": work["null"],
        "telemetry_validate_us": _validate_us(work_frames),
        "bridge_rtt_ms": _rtt(rtt_frames),
        "malformed_frames_per_s": round(_malformed_per_s(malformed_s)),
    }


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--client":
        print(json.dumps(asyncio.run(_client(sys.argv[2], int(sys.argv[3])))))
    else:
        print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
