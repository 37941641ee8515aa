"""The live view's server side: a hub that turns what controllers publish into snapshots for
browsers, without ever slowing the simulator's loop.

- `ViewHub.wrap(factory)` puts a thin `ViewController` around each controller. While nobody
  watches it only checks one flag per frame: no subscription to the planner's publishers
  (planner.observer), so the planner and the policy build no snapshot either.
- While somebody watches, it subscribes to the controller's and the policy's publishers
  (decisions, safety predictions, Q-values and the 45x3 grid), keeps the points the car has
  consumed, and at most `max_hz` times a second (wall time) pushes one JSON frame to the hub.
- Each viewer holds at most one unsent frame: a newer one replaces it (latest wins), so a slow
  or stalled viewer loses frames and the controller never waits for a socket.

With `record` (an open text file) the hub also writes every frame it pushes, one JSON line
each after the track's, whether or not a browser watches: `lanechange serve --view-record`;
`lanechange view` replays such a file with the decisions, Q-values and predictions in it.

Speed, acceleration and jerk are measured on the consumed points the way the simulator's
monitors do (planner.limits). "Incidents seen" are the view's own estimate at push time (speed,
acceleration, jerk over the limits, a car's box on the ego's, the ego outside the lanes); the
simulator's monitors are the ground truth (a `lanechange sim --trace` replay shows those).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import IO, Any

import numpy as np

from planner import limits
from planner.controller import Controller, ControllerFactory
from planner.messages import Control, Telemetry
from planner.observer import Publisher, Snapshot
from planner.scene import LANE_COUNT, LANE_WIDTH_M, lane_of

log = logging.getLogger("bridge.view")

MAX_HZ = 10.0
MAX_VIEWERS = 8
DECISIONS_KEPT = 8
CONSUMED_SHOWN = 60
CARS_WITHIN_M = 160.0
LINE_STEP_M = 2.0
MPH_TO_MPS = 0.44704
CAR_LENGTH_M = 4.47
CAR_WIDTH_M = 2.43
LIMITS = {
    "speed_mps": limits.SPEED_LIMIT_MPH * MPH_TO_MPS,
    "accel_mps2": limits.ACCEL_LIMIT_MPS2,
    "jerk_mps3": limits.JERK_LIMIT_MPS3,
}
INCIDENTS = ("speed_limit", "max_accel", "max_jerk", "collision", "out_of_lane")


def dumps(doc: Any) -> str:
    """Compact JSON, non-finite numbers as null (browsers reject NaN)."""
    try:
        return json.dumps(doc, separators=(",", ":"), allow_nan=False)
    except ValueError:  # rare: walk the document only when a NaN or infinity is in it
        return json.dumps(_finite(doc), separators=(",", ":"), allow_nan=False)


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def track_message(track: Any) -> dict[str, Any]:
    """The lane lines of a track (duck-typed planner.track.Track) as polylines every 2 m:
    d = 0 (the centre line), 4, 8 and 12 m."""
    s = np.arange(0.0, float(track.max_s), LINE_STEP_M)
    lines = []
    for k in range(LANE_COUNT + 1):
        d_m = k * LANE_WIDTH_M
        x, y = track.to_xy(s, np.full_like(s, d_m))
        lines.append(
            {"d_m": d_m, "x": np.round(x, 2).tolist(), "y": np.round(y, 2).tolist()},
        )
    return {"type": "track", "length_m": round(float(track.max_s), 3), "lines": lines}


class Viewer:
    """One browser: a slot for the latest unsent frame, and a wake-up for its sender task."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self._loop_thread = threading.get_ident()
        self._latest: str | None = None
        self._ready = asyncio.Event()
        self.offered = 0
        self.dropped = 0  # frames replaced before they were sent
        self.track_version = 0

    def offer(self, text: str) -> None:
        """Called in the controller's thread; never blocks."""
        self.offered += 1
        if self._latest is not None:
            self.dropped += 1
        self._latest = text
        if threading.get_ident() == self._loop_thread:
            self._ready.set()
        else:
            with contextlib.suppress(RuntimeError):  # the loop is closing
                self.loop.call_soon_threadsafe(self._ready.set)

    async def next_frame(self) -> str:
        """Wait for a frame, take it (the slot is empty again)."""
        while True:
            await self._ready.wait()
            self._ready.clear()
            text, self._latest = self._latest, None
            if text is not None:
                return text


class ViewHub:
    """Viewers and the frame rate; shared by every connection of one server."""

    def __init__(
        self,
        *,
        max_hz: float = MAX_HZ,
        max_viewers: int = MAX_VIEWERS,
        clock: Callable[[], float] = time.monotonic,
        record: IO[str] | None = None,
    ) -> None:
        self.record = record
        self.min_interval_s = 1.0 / max_hz
        self.max_viewers = max_viewers
        self.clock = clock
        self._viewers: tuple[Viewer, ...] = ()
        self._lock = threading.Lock()
        self._last_push_s = -math.inf
        self._track_key: int | None = None
        self.track_text: str | None = None
        self.track_version = 0
        self.frames_pushed = 0
        self.viewers_total = 0
        self.connections = 0

    # ---- viewers -------------------------------------------------------------------------
    @property
    def watched(self) -> bool:
        return bool(self._viewers) or self.record is not None

    @property
    def viewers(self) -> tuple[Viewer, ...]:
        return self._viewers

    def attach(self, loop: asyncio.AbstractEventLoop) -> Viewer | None:
        """A new viewer, or None when `max_viewers` are already attached."""
        with self._lock:
            if len(self._viewers) >= self.max_viewers:
                return None
            viewer = Viewer(loop)
            self._viewers = (*self._viewers, viewer)
            self.viewers_total += 1
            return viewer

    def detach(self, viewer: Viewer) -> None:
        with self._lock:
            self._viewers = tuple(v for v in self._viewers if v is not viewer)

    # ---- content -------------------------------------------------------------------------
    def set_track(self, track: Any) -> None:
        """Remember the track's lane lines (computed once per track object)."""
        if id(track) == self._track_key:
            return
        self.track_text = dumps(track_message(track))
        self._track_key = id(track)
        self.track_version += 1
        if self.record is not None:
            self.record.write(self.track_text + "\n")

    def due(self) -> bool:
        """True when a frame may be pushed now (watched, and the rate allows)."""
        return self.watched and self.clock() - self._last_push_s >= self.min_interval_s

    def push(self, frame: dict[str, Any]) -> None:
        self._last_push_s = self.clock()
        text = dumps(frame)
        self.frames_pushed += 1
        for viewer in self._viewers:
            viewer.offer(text)
        if self.record is not None:
            with self._lock:  # controllers of several connections may push at once
                self.record.write(text + "\n")

    def wrap(self, factory: ControllerFactory) -> ControllerFactory:
        """A factory making the same controllers, each behind a ViewController."""

        def make() -> Controller:
            inner = factory()
            with self._lock:
                self.connections += 1
                number = self.connections
            return ViewController(inner, self, number)

        return make

    def health(self) -> dict[str, Any]:
        """A /healthz extra."""
        viewers = self._viewers
        return {
            "view": {
                "viewers": len(viewers),
                "frames_pushed": self.frames_pushed,
                "frames_dropped": sum(v.dropped for v in viewers),
            }
        }


class ViewController:
    """A controller seen by the view: same controls; records what the page needs while watched."""

    def __init__(self, inner: Controller, hub: ViewHub, number: int = 1) -> None:
        self.inner = inner
        self.hub = hub
        self.number = number
        publishers = (
            getattr(inner, "observers", None),
            getattr(getattr(inner, "policy", None), "observers", None),
        )
        self._publishers = [p for p in publishers if isinstance(p, Publisher)]
        self._subscribed = False
        self._failed = False
        track = getattr(inner, "track", None)
        if track is not None and hasattr(track, "to_xy"):
            try:
                hub.set_track(track)
            except Exception:  # no lane lines is better than no controller
                log.exception("could not compute the track's lane lines for the view")
        self._reset()

    def _reset(self) -> None:
        self._decisions: deque[Snapshot] = deque(maxlen=DECISIONS_KEPT)
        self._pending_q: Snapshot | None = None
        self._q: Snapshot | None = None
        self._safety: Snapshot | None = None
        self._trail_x: deque[float] = deque(maxlen=CONSUMED_SHOWN)
        self._trail_y: deque[float] = deque(maxlen=CONSUMED_SHOWN)
        self._motion = MotionReadings()
        self._sent: Control | None = None
        self._latencies_ms: deque[float] = deque(maxlen=256)
        self._flags = dict.fromkeys(INCIDENTS, False)
        self._incidents = dict.fromkeys(INCIDENTS, 0)

    @property
    def last_decision(self) -> Any:
        """Passed through, so an ops monitor around this wrapper still sees the decisions."""
        return getattr(self.inner, "last_decision", None)

    # ---- the controller protocol ---------------------------------------------------------
    def on_telemetry(self, telemetry: Telemetry) -> Control:
        watched = self.hub.watched and not self._failed
        if watched != self._subscribed:
            self._subscribe(watched)
        if not watched:
            return self.inner.on_telemetry(telemetry)
        started = time.perf_counter()
        control = self.inner.on_telemetry(telemetry)
        latency_ms = (time.perf_counter() - started) * 1e3
        try:
            self._record(telemetry, control, latency_ms)
            if self.hub.due():
                self.hub.push(self.frame(telemetry, control))
        except Exception:  # the view must never cost a frame
            log.exception("live view failed; this connection stops feeding it")
            self._failed = True
            self._subscribe(False)
        return control

    def _subscribe(self, on: bool) -> None:
        for publisher in self._publishers:
            if on:
                publisher.subscribe(self._observe)
            else:
                publisher.unsubscribe(self._observe)
        self._subscribed = on
        if not on:
            self._reset()

    def _observe(self, topic: str, snapshot: Snapshot) -> None:
        if topic == "q":
            self._pending_q = snapshot
            self._q = snapshot
        elif topic == "decision":
            entry = dict(snapshot)
            if self._pending_q is not None:
                entry["q"] = self._pending_q["q"]
                self._pending_q = None
            self._decisions.appendleft(entry)
        elif topic == "safety":
            self._safety = snapshot

    def _record(self, t: Telemetry, control: Control, latency_ms: float) -> None:
        self._latencies_ms.append(latency_ms)
        sent = self._sent
        if sent is not None:
            consumed = len(sent.next_x) - len(t.previous_path_x)
            if 0 < consumed <= len(sent.next_x):
                self._trail_x.extend(sent.next_x[:consumed])
                self._trail_y.extend(sent.next_y[:consumed])
                self._motion.add(sent.next_x[:consumed], sent.next_y[:consumed])
        self._sent = control

    # ---- the frame -----------------------------------------------------------------------
    def frame(self, t: Telemetry, control: Control) -> dict[str, Any]:
        """The JSON frame a viewer draws (see bridge/static/view.js for its use)."""
        yaw = math.radians(t.yaw_deg)
        cos_y, sin_y = math.cos(yaw), math.sin(yaw)
        cars = []
        collision = False
        for row in t.sensor_fusion:
            car_id, x, y, vx, vy, _s, d = row
            if not 0.0 <= d <= 16.0:  # parked off the road before traffic spawns
                continue
            dx, dy = x - t.x_m, y - t.y_m
            if dx * dx + dy * dy > CARS_WITHIN_M**2:
                continue
            along, across = dx * cos_y + dy * sin_y, -dx * sin_y + dy * cos_y
            collision |= abs(along) < CAR_LENGTH_M and abs(across) < CAR_WIDTH_M
            cars.append(
                [int(car_id), round(x, 2), round(y, 2), round(math.atan2(vy, vx), 4),
                 round(math.hypot(vx, vy), 2)]
            )  # fmt: skip
        speed_mps = t.speed_mph * MPH_TO_MPS
        accel, jerk = self._motion.accel_mps2, self._motion.jerk_mps3
        self._count_incidents(
            speed_limit=speed_mps > LIMITS["speed_mps"],
            max_accel=accel is not None and accel >= LIMITS["accel_mps2"],
            max_jerk=jerk is not None and abs(jerk) >= LIMITS["jerk_mps3"],
            collision=collision,
            out_of_lane=not 0.8 <= t.d_m <= LANE_COUNT * LANE_WIDTH_M - 0.8,
        )
        consumed = [
            [round(x, 2), round(y, 2)] for x, y in zip(self._trail_x, self._trail_y, strict=True)
        ]
        stats = getattr(self.inner, "stats", None)
        return {
            "type": "frame",
            "source": "live",
            "connection": self.number,
            "t_s": round(float(getattr(self.inner, "sim_time_s", 0.0)), 2),
            "ego": {
                "x": round(t.x_m, 3),
                "y": round(t.y_m, 3),
                "yaw_rad": round(yaw, 4),
                "speed_mps": round(speed_mps, 3),
                "s_m": round(t.s_m, 2),
                "d_m": round(t.d_m, 3),
                "lane": lane_of(t.d_m),
                "target_lane": getattr(self.inner, "target_lane", None),
            },
            "cars": cars,
            "path": [
                [round(x, 2), round(y, 2)]
                for x, y in zip(control.next_x, control.next_y, strict=False)
            ],
            "consumed": consumed,
            "monitor": {
                "speed_mps": round(speed_mps, 3),
                "accel_mps2": None if accel is None else round(accel, 3),
                "jerk_mps3": None if jerk is None else round(jerk, 3),
                "limits": LIMITS,
            },
            "decisions": list(self._decisions),
            "q": self._q,
            "safety": self._safety,
            "counters": {
                "frames": getattr(stats, "frames", None),
                "decisions": getattr(stats, "decisions", None),
                "lane_changes": getattr(stats, "lane_changes", None),
                "vetoes": getattr(stats, "vetoes", None),
                "aborts": getattr(stats, "aborts", None),
                "incidents_seen": sum(self._incidents.values()),
                "latency_ms": round(self._latencies_ms[-1], 3),
                "latency_p99_ms": round(_p99(self._latencies_ms), 3),
            },
            "incidents": dict(self._incidents),
        }

    def _count_incidents(self, **flags: bool) -> None:
        for name, raised in flags.items():
            if raised and not self._flags[name]:
                self._incidents[name] += 1
            self._flags[name] = raised


def _p99(values: deque[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]


class MotionReadings:
    """The simulator's acceleration and jerk monitors (PROTOCOL.md §7, as planner.limits
    measures them) run incrementally over the consumed points: one reading per 10 points,
    one jerk per 5 readings, so the cost is spread over the frames."""

    def __init__(self) -> None:
        self._last: tuple[float, float] | None = None
        self._speeds: list[float] = []
        self._xs: list[float] = []
        self._ys: list[float] = []
        self._prev_mean_speed: float | None = None
        self._accels: list[float] = []
        self._prev_mean_accel: float | None = None
        self.accel_mps2: float | None = None
        self.jerk_mps3: float | None = None

    def add(self, xs: Sequence[float], ys: Sequence[float]) -> None:
        for x, y in zip(xs, ys, strict=True):
            last = self._last
            self._last = (x, y)
            if last is None:
                continue
            self._speeds.append(math.hypot(x - last[0], y - last[1]) / limits.DT_S)
            self._xs.append(x)
            self._ys.append(y)
            if len(self._speeds) == limits.WINDOW:
                self._window()

    def _window(self) -> None:
        v_mean = sum(self._speeds) / limits.WINDOW
        kappa = limits.window_curvature(np.array(self._xs), np.array(self._ys))
        self._speeds, self._xs, self._ys = [], [], []
        previous, self._prev_mean_speed = self._prev_mean_speed, v_mean
        if previous is None:  # the first window only primes the running mean
            return
        a_t = (v_mean - previous) / (limits.WINDOW * limits.DT_S)
        self.accel_mps2 = math.hypot(a_t, v_mean * v_mean * kappa)
        self._accels.append(self.accel_mps2)
        if len(self._accels) == limits.JERK_WINDOWS:
            mean_a = sum(self._accels) / limits.JERK_WINDOWS
            self._accels = []
            if self._prev_mean_accel is not None:
                span_s = limits.JERK_WINDOWS * limits.WINDOW * limits.DT_S
                self.jerk_mps3 = (mean_a - self._prev_mean_accel) / span_s
            self._prev_mean_accel = mean_a
