"""Live-view figures: does watching slow the simulator's loop?

`view_bridge_rtt_ms` is the bridge's round trip (telemetry sent -> control received) for the
mock simulator in lock-step (1 tick per frame, a separate process) driving the shipped
rule-based DQN, measured in the same run without viewers and with 3 viewers attached (in
another process, like browsers): two that read every frame and one stalled viewer that
never reads (a raw socket with a 4 KiB receive buffer, so its TCP window closes at once).
Phases alternate (none, viewers, none, viewers, ...) over the same seed, so both see the same
traffic and decisions and drifts in the machine's load fall on both; the target is a p99
within 10% of the no-viewer figure.

`view_controller_ms` is the producer's side alone, in one process without sockets: the time of
one `on_telemetry` of the wrapped controller over the same closed loop (mock world, same seed,
dense traffic so lane changes and safety checks happen), with nobody watching and with a
viewer attached (snapshots built, frames encoded at 10 Hz of wall time), alternating; its
`cpu_mean` is the thread's CPU time per frame, the figure a loaded machine cannot inflate.

Run alone: `python -m lanechange.benchmarks.view_bench [--quick]`.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import socket
import subprocess
import sys
import time
from typing import Any

from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from bridge.view import ViewHub
from lanechange.benchmarks.bridge_bench import _percentiles
from lanechange.policies import make_controller_factory

POLICY = "rule-based-dqn"
SEED = 7
WARMUP_FRAMES = 50
TARGET_RATIO = 1.10


async def _client(url: str, frames: int) -> list[float]:
    """The mock simulator's world, stepped in lock-step over one websocket; RTT per frame."""
    from websockets.asyncio.client import connect

    from mock_sim.api import MockSim

    sim = MockSim(seed=SEED)
    samples: list[float] = []
    async with connect(url, compression=None, max_size=None, ping_interval=None) as ws:
        for i in range(frames + WARMUP_FRAMES):
            text = sim.telemetry_frame()
            start = time.perf_counter()
            await ws.send(text)
            reply = await ws.recv()
            elapsed = (time.perf_counter() - start) * 1e3
            body = json.loads(str(reply)[2:])
            if body[0] != "control":
                raise RuntimeError(f"unexpected reply {str(reply)[:60]!r}")
            sim.apply_control(body[1]["next_x"], body[1]["next_y"])
            sim.advance(1)
            if i >= WARMUP_FRAMES:
                samples.append(elapsed)
    return samples


def _stalled_viewer(host: str, port: int) -> socket.socket:
    """A view websocket whose reader never reads (handshake sent, nothing received)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((host, port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET /view/ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            f"Origin: http://{host}:{port}\r\n\r\n"
        ).encode()
    )
    return sock


async def _viewers(host: str, port: int) -> None:
    """Two reading viewers and one stalled; prints `ready`, runs until stdin closes, then
    prints how many frames each reading viewer got."""
    from websockets.asyncio.client import connect

    stalled = _stalled_viewer(host, port)
    counts = [0, 0]
    origin = f"http://{host}:{port}"

    async def read(k: int) -> None:
        url = f"ws://{host}:{port}/view/ws"
        async with connect(url, origin=origin, max_size=None, close_timeout=1.0) as ws:
            async for message in ws:
                json.loads(message)
                counts[k] += 1

    tasks = [asyncio.create_task(read(k)) for k in range(2)]
    await asyncio.sleep(0.1)
    print("ready", flush=True)
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)
    for task in tasks:
        task.cancel()
    stalled.close()
    print(json.dumps(counts), flush=True)


def _run_client(url: str, frames: int) -> list[float]:
    done = subprocess.run(
        [sys.executable, "-m", "lanechange.benchmarks.view_bench", "--client", url, str(frames)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"bench client failed: {done.stderr.strip()[-300:]}")
    samples: list[float] = json.loads(done.stdout)
    return samples


def _controller_ms(frames: int, rounds: int) -> dict[str, Any]:
    from mock_sim.api import MockSim
    from planner.messages import Telemetry

    base = make_controller_factory(POLICY)
    wall: dict[str, list[float]] = {"no_viewers": [], "one_viewer": []}
    cpu: dict[str, list[float]] = {"no_viewers": [], "one_viewer": []}
    pushed = 0
    for _ in range(rounds):
        for name in wall:
            hub = ViewHub()
            controller = hub.wrap(base)()
            loop = asyncio.new_event_loop()
            if name == "one_viewer":
                hub.attach(loop)  # never read: the hub keeps one pending frame
            sim = MockSim(seed=SEED, traffic="dense", start="scattered")
            for i in range(frames + WARMUP_FRAMES):
                telemetry = Telemetry.model_validate(sim.telemetry())
                start, start_cpu = time.perf_counter(), time.thread_time()
                control = controller.on_telemetry(telemetry)
                if i >= WARMUP_FRAMES:
                    wall[name].append((time.perf_counter() - start) * 1e3)
                    cpu[name].append((time.thread_time() - start_cpu) * 1e3)
                sim.apply_control(control.next_x, control.next_y)
                sim.advance(1)
            loop.close()
            pushed += hub.frames_pushed
    figures: dict[str, Any] = {}
    for name in wall:
        figures[name] = _percentiles(wall[name])
        figures[name]["cpu_mean"] = round(sum(cpu[name]) / len(cpu[name]), 4)
    overhead = figures["one_viewer"]["cpu_mean"] - figures["no_viewers"]["cpu_mean"]
    figures["cpu_overhead_ms_per_frame"] = round(overhead, 4)
    figures["frames_pushed"] = pushed
    figures["note"] = "cpu_mean: this thread's CPU time, which other processes cannot inflate"
    return figures


def run(quick: bool) -> dict[str, Any]:
    frames, rounds = (300, 2) if quick else (500, 4)
    hub = ViewHub()
    factory = hub.wrap(make_controller_factory(POLICY))
    alone: list[float] = []
    watched: list[float] = []
    received = [0, 0]
    stalled_dropped = 0
    with BackgroundServer(BridgeSettings(port=0), factory, view=hub) as server:
        for _ in range(rounds):
            alone += _run_client(server.sim_url, frames)
            viewers = subprocess.Popen(
                [sys.executable, "-m", "lanechange.benchmarks.view_bench", "--viewers",
                 "127.0.0.1", str(server.port)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )  # fmt: skip
            assert viewers.stdin is not None and viewers.stdout is not None
            if viewers.stdout.readline().strip() != "ready":
                raise RuntimeError("bench viewers did not start")
            deadline = time.monotonic() + 15.0
            while len(hub.viewers) < 3 and time.monotonic() < deadline:
                time.sleep(0.01)  # all three attached before the client starts
            attached = len(hub.viewers)
            watched += _run_client(server.sim_url, frames)
            stalled_dropped += max((v.dropped for v in hub.viewers), default=0)
            viewers.stdin.close()
            counts = json.loads(viewers.stdout.readline() or "[0, 0]")
            received = [a + b for a, b in zip(received, counts, strict=True)]
            try:
                viewers.wait(30)
            except subprocess.TimeoutExpired:  # it has reported; do not wait on its goodbyes
                viewers.kill()
                viewers.wait(5)
            if attached != 3:
                raise RuntimeError(f"expected 3 viewers attached, found {attached}")
    base, view = _percentiles(alone), _percentiles(watched)
    ratio = view["p99"] / base["p99"] if base["p99"] else float("nan")
    return {
        "view_bridge_rtt_ms": {
            "controller": POLICY,
            "client": "mock_sim world, lock-step, 1 tick per frame, separate process",
            "no_viewers": base,
            "three_viewers_one_stalled": view,
            "p99_ratio": round(ratio, 3),
            "target_p99_ratio": TARGET_RATIO,
            "met": ratio <= TARGET_RATIO,
            "frames_pushed": hub.frames_pushed,
            "frames_read_by_each_reading_viewer": received,
            "stalled_viewer_frames_dropped": stalled_dropped,
        },
        "view_controller_ms": _controller_ms(*((500, 1) if quick else (1000, 2))),
    }


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--client":
        print(json.dumps(asyncio.run(_client(sys.argv[2], int(sys.argv[3])))))
    elif len(sys.argv) == 4 and sys.argv[1] == "--viewers":
        asyncio.run(_viewers(sys.argv[2], int(sys.argv[3])))
    else:
        print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
