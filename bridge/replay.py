"""Replay: the live view's page for a trace that `lanechange sim --trace` recorded.

`load_trace` reads the JSON lines (one per 0.02 s physics tick: ego, traffic, the simulator's
incident flags and monitor readings, the path when a new one arrived) and keeps one frame per
`every_s` of simulated time in the live view's frame format (bridge.view), so the same page
draws it. A flag raised on any tick between two kept frames shows on the later one, and
incidents are counted as the simulator counts them (rising edges, every tick). The trace is the
simulator's side: decisions, Q-values and safety predictions are the server's and not in it.

`load_trace` also takes a recording of the live view (`lanechange serve --view-record FILE`:
the track's lane lines, then the frames the view pushed, with decisions, Q-values and safety
predictions); a connection that starts again at t = 0 continues the timeline.

`ReplayApp` serves the page, `/view/info`, `/view/track.json` and `/view/replay.json`;
`ReplayServer` runs it under uvicorn (blocking or in a thread).
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import uvicorn

from bridge.server import BridgeStartError, bind_socket
from bridge.view import CARS_WITHIN_M, CONSUMED_SHOWN, LIMITS, dumps, track_message
from bridge.view_web import Receive, Scope, Send, info_document, refuse_websocket, serve_http

EVERY_S = 0.1
_EGO_KEYS = ("x_m", "y_m", "yaw_rad", "speed_mps", "s_m", "d_m")


class TraceError(ValueError):
    """A trace file that cannot be replayed; the message is one line for the user."""


@dataclass
class Replay:
    frames: list[dict[str, Any]]
    run: dict[str, Any] = field(default_factory=dict)
    ticks: int = 0
    track: dict[str, Any] | None = None  # lane lines, when the file carries them

    @property
    def start_s(self) -> float:
        return float(self.frames[0]["t_s"])

    @property
    def end_s(self) -> float:
        return float(self.frames[-1]["t_s"])

    def document(self, source: str) -> dict[str, Any]:
        return {
            "source": source,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "ticks": self.ticks,
            "run": self.run,
            "frames": self.frames,
        }


def _record(line: str, where: str) -> dict[str, Any]:
    try:
        record = json.loads(line)
    except json.JSONDecodeError as error:
        raise TraceError(f"{where}: not a JSON line ({error.msg})") from None
    if not isinstance(record, dict):
        raise TraceError(f"{where}: not a `lanechange sim --trace` record (a JSON object)")
    ego = record.get("ego")
    missing = [k for k in ("t_s", "ego", "traffic", "incidents") if k not in record]
    if not missing and isinstance(ego, dict):
        missing = [f"ego.{k}" for k in _EGO_KEYS if not isinstance(ego.get(k), int | float)]
    if missing:
        raise TraceError(
            f"{where}: not a `lanechange sim --trace` record (no {', '.join(missing)})"
        )
    return record


class _Reader:
    """Running state over the ticks: path, incident edges, lane changes."""

    def __init__(self) -> None:
        self.path_x: list[float] = []
        self.path_y: list[float] = []
        self.flags: dict[str, bool] = {}
        self.counts: dict[str, int] = {}
        self.raised_since_frame: set[str] = set()
        self.lane: int | None = None
        self.lane_changes = 0
        self.ticks = 0
        self.trail: deque[list[float]] = deque(maxlen=CONSUMED_SHOWN)  # points driven

    def take(self, r: dict[str, Any]) -> None:
        self.ticks += 1
        self.trail.append([float(r["ego"]["x_m"]), float(r["ego"]["y_m"])])
        control = r.get("control")
        if isinstance(control, dict):
            self.path_x = list(control.get("x") or [])
            self.path_y = list(control.get("y") or [])
        for name, raised in dict(r["incidents"]).items():
            if raised and not self.flags.get(name, False):
                self.counts[name] = self.counts.get(name, 0) + 1
            self.counts.setdefault(name, 0)
            self.flags[name] = bool(raised)
            if raised:
                self.raised_since_frame.add(name)
        lane = int(r["ego"].get("lane", -1))
        if self.lane is not None and lane != self.lane:
            self.lane_changes += 1
        self.lane = lane

    def frame(self, r: dict[str, Any]) -> dict[str, Any]:
        ego = r["ego"]
        x0, y0 = float(ego["x_m"]), float(ego["y_m"])
        cars = []
        for car in r["traffic"]:
            x, y = float(car["x_m"]), float(car["y_m"])
            if (x - x0) ** 2 + (y - y0) ** 2 > CARS_WITHIN_M**2:
                continue
            vx, vy = float(car.get("vx_mps", 0.0)), float(car.get("vy_mps", 0.0))
            heading = math.atan2(vy, vx) if vx or vy else float(ego["yaw_rad"])
            cars.append([int(car["id"]), x, y, round(heading, 4), round(math.hypot(vx, vy), 2)])
        i = int(r.get("path_i", 0))
        path = [[x, y] for x, y in zip(self.path_x[i:], self.path_y[i:], strict=False)]
        monitor = r.get("monitor") or {}
        now = sorted(self.raised_since_frame)
        self.raised_since_frame = set()
        return {
            "type": "frame",
            "source": "trace",
            "t_s": float(r["t_s"]),
            "ego": {
                "x": x0,
                "y": y0,
                "yaw_rad": float(ego["yaw_rad"]),
                "speed_mps": float(ego["speed_mps"]),
                "s_m": float(ego["s_m"]),
                "d_m": float(ego["d_m"]),
                "lane": self.lane,
            },
            "cars": cars,
            "path": path,
            "consumed": list(self.trail),
            "monitor": {
                "speed_mps": float(ego["speed_mps"]),
                "accel_mps2": monitor.get("accel_mps2"),
                "jerk_mps3": monitor.get("jerk_mps3"),
                "limits": LIMITS,
            },
            "decisions": [],
            "q": None,
            "safety": None,
            "counters": {
                "ticks": self.ticks,
                "lane_changes": self.lane_changes,
                "incidents_seen": sum(self.counts.values()),
            },
            "incidents": dict(self.counts),
            "incidents_now": now,
        }


def load_trace(path: Path, every_s: float = EVERY_S) -> Replay:
    """The frames of a `lanechange sim --trace` file, one per `every_s` of simulated time.
    Raises TraceError (one line) for a file that is missing, empty or not such a trace; a
    last line cut short (a run that was killed) is skipped."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, "strerror", None) or str(error)
        raise TraceError(f"cannot read {path}: {reason}") from None
    lines = text.split("\n")
    cut_short = not text.endswith("\n") and len(lines) > 1
    first = next((line for line in lines if line.strip()), "")
    if first.startswith('{"type":'):
        return _view_recording(path, lines, cut_short)
    reader = _Reader()
    frames: list[dict[str, Any]] = []
    run: dict[str, Any] = {}
    last_kept = -math.inf
    last: dict[str, Any] | None = None
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = _record(line, f"{path}:{number}")
        except TraceError:
            if cut_short and number == len(lines):
                break
            raise
        if isinstance(record.get("run"), dict) and not run:
            run = record["run"]
        reader.take(record)
        last = record
        if float(record["t_s"]) - last_kept >= every_s - 1e-9:
            last_kept = float(record["t_s"])
            frames.append(reader.frame(record))
            last = None
    if last is not None:  # the end of the run is always shown
        frames.append(reader.frame(last))
    if not frames:
        raise TraceError(f"{path} holds no ticks: record one with `lanechange sim --trace FILE`")
    return Replay(frames, run, reader.ticks)


def _view_recording(path: Path, lines: list[str], cut_short: bool) -> Replay:
    """The frames of a live-view recording, on one continuous timeline."""
    track: dict[str, Any] | None = None
    frames: list[dict[str, Any]] = []
    offset_s = 0.0
    last_s = -math.inf
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            if cut_short and number == len(lines):
                break
            raise TraceError(f"{path}:{number}: not a JSON line ({error.msg})") from None
        kind = record.get("type") if isinstance(record, dict) else None
        if kind == "track":
            track = record
        elif kind == "frame" and isinstance(record.get("ego"), dict) and "t_s" in record:
            t_s = float(record["t_s"]) + offset_s
            if t_s < last_s:  # a new connection: its sim time starts again
                offset_s = last_s
                t_s = float(record["t_s"]) + offset_s
            record["t_s"] = round(t_s, 2)
            if offset_s:  # the times inside the frame move with it
                for inner in [record.get("safety"), *(record.get("decisions") or [])]:
                    if isinstance(inner, dict) and isinstance(inner.get("t_s"), int | float):
                        inner["t_s"] = round(inner["t_s"] + offset_s, 2)
            last_s = t_s
            frames.append(record)
        else:
            raise TraceError(f"{path}:{number}: not a live-view frame (`serve --view-record`)")
    if not frames:
        raise TraceError(f"{path} holds no frames: the view records only while a simulator drives")
    return Replay(frames, {"recorded_by": "lanechange serve --view-record"}, 0, track)


class ReplayApp:
    """ASGI app: the view's page and one replay's documents. Read-only, GET only."""

    def __init__(self, replay: Replay, track: Any, source: str) -> None:
        replay_body = dumps(replay.document(source)).encode()
        lines = replay.track if replay.track is not None else track_message(track)
        track_body = dumps(lines).encode()
        self.documents = {
            "/view/info": info_document("replay", source=source),
            "/view/track.json": lambda: track_body,
            "/view/replay.json": lambda: replay_body,
        }

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            await serve_http(scope, send, self.documents)
        elif scope["type"] == "websocket":
            await receive()
            await refuse_websocket(scope, send, 404, "a replay has no websocket\n")


class ReplayServer:
    """A ReplayApp under uvicorn on host:port (0: a free port): `run()` blocks, or use `with`
    for a background thread (tests)."""

    def __init__(self, app: ReplayApp, host: str = "127.0.0.1", port: int = 0) -> None:
        self.sock = bind_socket(host, port)
        self.host = host
        self.port = int(self.sock.getsockname()[1])
        config = uvicorn.Config(
            app,
            http="h11",
            ws="websockets-sansio",
            lifespan="off",
            log_config=None,
            log_level="warning",
            access_log=False,
            server_header=False,
            timeout_graceful_shutdown=2,
        )
        self.server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def run(self) -> None:
        try:
            self.server.run(sockets=[self.sock])
        finally:
            self.sock.close()

    def __enter__(self) -> ReplayServer:
        self._thread = threading.Thread(target=self.run, name="replay", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 10.0
        while not self.server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise BridgeStartError(f"replay server did not start on port {self.port}")
            time.sleep(0.005)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(5.0)
        with contextlib.suppress(OSError):
            self.sock.close()
