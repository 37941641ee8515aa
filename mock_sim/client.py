"""The mock simulator on the wire: an asyncio websocket client that behaves like the real one.

It connects to ws://HOST:PORT/socket.io/?EIO=4&transport=websocket with no Origin and no
compression, emits one telemetry per open/control/manual (data when a physics step has run
since the last data frame, else `42["telemetry",null]`), sends `2` after connect and every 25 s
once answered, answers `2` with `3`, fragments frames above 1016 bytes, and reconnects at once
when the server goes away (PROTOCOL.md §1-2, §6). Where the real simulator silently stalls or
drops the connection, it does the same and prints one line saying why (a protocol checker).

Invariant: the world is only advanced here through MockSim.advance/apply_control, in the same
order an API user would call them, so the same seed and controls give the same lap.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlsplit

import websockets
from websockets.asyncio.client import ClientConnection, connect

from mock_sim import wire
from mock_sim.api import MockSim
from mock_sim.world import DT_S, World

SIM_PATH = "/socket.io/?EIO=4&transport=websocket"
PING_INTERVAL_S = 25.0
MAX_TICKS_PER_FRAME = 16  # Unity's Maximum Allowed Timestep 0.333 s
REALTIME_FPS = 60.0
USER_AGENT = "websocket-sharp/1.0"


class SimClientError(Exception):
    """The run could not start (server unreachable, bad URL): a one-line message."""


def simulator_url(url: str) -> str:
    """The URL the real simulator would use on this host and port (adds the socket.io path when
    the given URL has none)."""
    parts = urlsplit(url)
    if parts.scheme not in ("ws", "wss") or not parts.hostname:
        raise SimClientError(f"--url must look like ws://127.0.0.1:4567, got {url!r}")
    if parts.path in ("", "/") and not parts.query:
        return f"{parts.scheme}://{parts.netloc}{SIM_PATH}"
    return url


@dataclass
class ClientOptions:
    """How the client paces and bounds a run."""

    laps: int = 1
    ticks_per_cycle: int = 1
    realtime: bool = False
    null_frames: int = 1  # null telemetries before each data frame in lockstep (0 to skip)
    max_wall_s: float | None = None
    connect_timeout_s: float = 10.0  # how long to keep retrying an unreachable server
    stall_timeout_s: float = 5.0  # no frame from the server for this long ends the run
    max_sim_s_per_lap: float = 1800.0
    manual_only_limit: int = 5000  # data answered by manual this many times in a row = stall
    trace_path: Path | None = None
    log: Callable[[str], None] = field(default=lambda line: print(line, file=sys.stderr))
    progress: Callable[[MockSim], None] | None = None  # called per lap and every progress_s
    progress_s: float = 10.0


class _Run:
    """State of one client run across reconnects."""

    def __init__(self, sim: MockSim, url: str, options: ClientOptions) -> None:
        self.sim = sim
        self.url = url
        self.opt = options
        self.server_process = True  # the first emission after open carries data
        self.simulator_process = False  # becomes true on the first control, never reset
        self.nulls_pending = 0
        self.laps: list[dict[str, Any]] = []
        self.end_reason = ""
        self.stall_reasons: list[str] = []
        self.frames_in = 0
        self.frames_out = 0
        self.data_frames = 0
        self.null_frames = 0
        self.reconnects = 0
        self.zero_point_replies = 0
        self.manual_streak = 0
        self.started = time.monotonic()
        self.rt_origin = time.monotonic()
        self.rt_ticks = 0
        self.ping_answered = True
        self.last_progress = time.monotonic()
        self.trace: IO[str] | None = None
        self.traced_controls = -1  # controls_applied when the last traced path was written
        self.done = asyncio.Event()

    # -- emission ---------------------------------------------------------------------------

    def _ticks_due(self) -> int:
        if not self.opt.realtime:
            return self.opt.ticks_per_cycle
        due = int((time.monotonic() - self.rt_origin) / DT_S) - self.rt_ticks
        if due > MAX_TICKS_PER_FRAME:  # Unity drops the time beyond 0.333 s per frame
            self.rt_origin += (due - MAX_TICKS_PER_FRAME) * DT_S
            due = MAX_TICKS_PER_FRAME
        return max(due, 0)

    def _run_ticks(self, ticks: int) -> None:
        sim = self.sim
        hook = self._trace_tick if self.trace is not None else None
        for _ in range(ticks):
            sim.advance(1, hook)
            self.rt_ticks += 1
            if sim.lap_completed:
                self._close_lap("lap completed")
                if self.done.is_set():
                    return
            elif sim.lap_summary()["sim_time_s"] > self.opt.max_sim_s_per_lap:
                self._stop(
                    f"lap not completed within {self.opt.max_sim_s_per_lap:.0f} s of simulated "
                    f"time (the car drove {sim.lap_summary()['distance_m']:.0f} m)"
                )
                return

    def _close_lap(self, reason: str) -> None:
        summary = self.sim.begin_lap()
        summary["end_reason"] = reason
        self.laps.append(summary)
        self._report_progress(force=True)
        if len(self.laps) >= self.opt.laps:
            self.end_reason = reason
            self.done.set()

    def _report_progress(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.opt.progress is not None and (
            force or now - self.last_progress > self.opt.progress_s
        ):
            self.last_progress = now
            self.opt.progress(self.sim)

    def _stop(self, reason: str) -> None:
        if self.done.is_set():
            return
        summary = self.sim.begin_lap()
        summary["end_reason"] = reason
        self.laps.append(summary)
        self.end_reason = reason
        self.opt.log(f"mock_sim: stopped: {reason}")
        self.done.set()

    def next_frame(self) -> str:
        """What EmitTelemetry sends for this rendered frame (advancing physics first)."""
        if self.nulls_pending > 0 and not self.opt.realtime:
            self.nulls_pending -= 1
            return self._null()
        ticks = self._ticks_due()
        if ticks > 0 and (self.simulator_process or self.opt.realtime):
            self._run_ticks(ticks)
            if self.simulator_process:
                self.server_process = True
        if self.server_process:
            self.server_process = False
            self.nulls_pending = self.opt.null_frames
            self.data_frames += 1
            if self.data_frames % 256 == 0:
                self._report_progress()
            return self.sim.telemetry_frame()
        return self._null()

    def _null(self) -> str:
        self.null_frames += 1
        return wire.NULL_TELEMETRY

    def _trace_tick(self, world: World) -> None:
        """One line per tick: ego, traffic, incident flags, the monitors' last readings and
        how far along its path the ego is (`path_i`); the path itself (as kept after the
        closest-point trim, 1 cm) when a new control arrived; the run's set-up on the first."""
        assert self.trace is not None
        record: dict[str, Any] = {
            "tick": world.ticks,
            "t_s": round(world.ticks * DT_S, 2),
            "ego": {k: round(v, 4) for k, v in world.ego_state().items()},
            "traffic": world.traffic_state(),
            "incidents": world.incident_flags(),
            "monitor": {
                "accel_mps2": round(world.monitor.last_accel, 3),
                "jerk_mps3": round(world.monitor.last_jerk, 3),
            },
            "path_i": world.path_i,
        }
        if self.traced_controls < 0:
            record["run"] = {
                "map": str(self.sim.track.path),
                "traffic": world.traffic_config.name,
                "seed": world.seed,
                "dt_s": DT_S,
            }
        if world.controls_applied != self.traced_controls:
            self.traced_controls = world.controls_applied
            record["control"] = {
                "x": [round(v, 2) for v in world.path_x],
                "y": [round(v, 2) for v in world.path_y],
            }
        self.trace.write(json.dumps(record, separators=(",", ":")) + "\n")

    # -- connection -------------------------------------------------------------------------

    async def send(self, ws: ClientConnection, text: str) -> None:
        self.frames_out += 1
        parts = wire.fragments(text)
        if len(parts) == 1:
            await ws.send(parts[0])
        else:
            await ws.send(iter(parts))

    async def emit(self, ws: ClientConnection) -> None:
        if self.opt.realtime:
            # Rendered frames at REALTIME_FPS: a reply takes effect on the next frame.
            frame_s = 1.0 / REALTIME_FPS
            now = time.monotonic()
            await asyncio.sleep(frame_s - ((now - self.rt_origin) % frame_s))
        frame = self.next_frame()
        if self.done.is_set():
            return
        await self.send(ws, frame)

    async def pinger(self, ws: ClientConnection) -> None:
        await asyncio.sleep(0.005)
        while True:
            if self.ping_answered:
                self.ping_answered = False
                await ws.send(wire.PING)
            await asyncio.sleep(PING_INTERVAL_S)

    async def session(self, ws: ClientConnection) -> str:
        """Drive one connection until it closes or the run ends; returns why it ended."""
        self.ping_answered = True
        await self.emit(ws)  # the open event
        ping_task = asyncio.create_task(self.pinger(ws))
        try:
            while not self.done.is_set():
                if self._wall_exceeded():
                    self._stop(f"max wall time of {self.opt.max_wall_s} s reached")
                    break
                try:
                    message = await asyncio.wait_for(ws.recv(), timeout=self.opt.stall_timeout_s)
                except TimeoutError:
                    why = "; ".join(self.stall_reasons[-1:]) or "the server sent nothing"
                    self._stop(
                        f"stall: no frame from the server for {self.opt.stall_timeout_s} s ({why})"
                    )
                    break
                self.frames_in += 1
                await self.handle(ws, message)
        except websockets.ConnectionClosed:
            return "closed"
        finally:
            ping_task.cancel()
        return "done"

    async def handle(self, ws: ClientConnection, message: str | bytes) -> None:
        frame = wire.parse_server_message(message)
        action = frame.action
        if action is wire.Action.CONTROL:
            self.manual_streak = 0
            if not frame.next_x:
                self.zero_point_replies += 1
            self.sim.apply_control(frame.next_x, frame.next_y)
            self.simulator_process = True
            await self.emit(ws)
        elif action is wire.Action.MANUAL:
            if not self.simulator_process:
                self.manual_streak += 1
                if self.manual_streak >= self.opt.manual_only_limit:
                    self._stop(
                        "stall: the server answers every telemetry with manual and never sends "
                        "control, so the simulator never starts driving (PROTOCOL.md §2)"
                    )
                    return
            await self.emit(ws)
        elif action is wire.Action.PONG:
            await ws.send(wire.PONG)
        elif action is wire.Action.PING_ANSWERED:
            self.ping_answered = True
        elif action is wire.Action.OPEN:
            self.opt.log(f"mock_sim: protocol: {frame.reason}")
            await self.emit(ws)
        elif action is wire.Action.STALL:
            self.stall_reasons.append(frame.reason)
            self.opt.log(f"mock_sim: protocol: real simulator would stall here: {frame.reason}")
        elif action is wire.Action.DROP:
            self.opt.log(f"mock_sim: protocol: real simulator drops the connection: {frame.reason}")
            ws.transport.abort()
            raise websockets.ConnectionClosedError(None, None)

    def _wall_exceeded(self) -> bool:
        limit = self.opt.max_wall_s
        return limit is not None and time.monotonic() - self.started > limit

    async def run(self) -> list[dict[str, Any]]:
        unreachable_since: float | None = None
        said_unreachable = False
        while not self.done.is_set():
            if self._wall_exceeded():
                self._stop(f"max wall time of {self.opt.max_wall_s} s reached")
                break
            try:
                ws = await connect(
                    self.url,
                    origin=None,
                    compression=None,
                    user_agent_header=USER_AGENT,
                    ping_interval=None,
                    max_size=None,
                    proxy=None,
                    open_timeout=self.opt.connect_timeout_s,
                    close_timeout=1.0,
                )
            except (OSError, websockets.InvalidHandshake, TimeoutError) as error:
                now = time.monotonic()
                if unreachable_since is None:
                    unreachable_since = now
                if not said_unreachable:
                    self.opt.log(
                        f"mock_sim: server not reachable at {self.url} ({error}); retrying "
                        f"for up to {self.opt.connect_timeout_s:g} s, like the real simulator"
                    )
                    said_unreachable = True
                if now - unreachable_since > self.opt.connect_timeout_s:
                    if not self.laps and self.sim.ticks == 0:
                        raise SimClientError(
                            f"server not reachable at {self.url} after "
                            f"{self.opt.connect_timeout_s:g} s of retries ({error}); start the "
                            "server first or pass a longer --connect-timeout"
                        ) from error
                    self._stop(
                        f"server went away and stayed unreachable for "
                        f"{self.opt.connect_timeout_s:g} s"
                    )
                    break
                await asyncio.sleep(0.02)  # the real client retries at once; spare the CPU
                continue
            if unreachable_since is not None or self.frames_in:
                self.reconnects += int(self.frames_in > 0 or self.sim.ticks > 0)
            unreachable_since, said_unreachable = None, False
            try:
                async with ws:
                    ended = await self.session(ws)
                    if ended == "done" and self.done.is_set():
                        # Application quit: socket.io close then engine.io close.
                        try:
                            await ws.send("41")
                            await ws.send("1")
                        except websockets.ConnectionClosed:
                            pass
            except websockets.ConnectionClosed:
                pass
        return self.laps


async def run_laps_async(
    url: str,
    laps: int = 1,
    seed: int = 0,
    traffic: str = "udacity",
    map_path: Path | str | None = None,
    ticks_per_cycle: int = 1,
    realtime: bool = False,
    trace_path: Path | str | None = None,
    max_wall_s: float | None = None,
    *,
    options: ClientOptions | None = None,
    sim: MockSim | None = None,
) -> list[dict[str, Any]]:
    """Drive a server like the real simulator until `laps` laps are done (or a bound is hit).

    Returns one summary per lap (the last one has completed_lap False and an end_reason when the
    run stopped early). Raises SimClientError when the server is never reachable.
    """
    if laps < 1:
        raise SimClientError(f"laps must be >= 1, got {laps}")
    if ticks_per_cycle < 1:
        raise SimClientError(f"ticks per cycle must be >= 1, got {ticks_per_cycle}")
    opt = options or ClientOptions()
    opt.laps, opt.ticks_per_cycle, opt.realtime = laps, ticks_per_cycle, realtime
    opt.max_wall_s = max_wall_s if max_wall_s is not None else opt.max_wall_s
    if trace_path is not None:
        opt.trace_path = Path(trace_path)
    world = sim or MockSim(map_path=map_path, traffic=traffic, seed=seed)
    run = _Run(world, simulator_url(url), opt)
    if opt.trace_path is not None:
        run.trace = opt.trace_path.open("w")
    try:
        return await run.run()
    finally:
        if run.trace is not None:
            run.trace.close()
        _LAST_RUN_STATS.clear()
        _LAST_RUN_STATS.update(
            {
                "frames_in": run.frames_in,
                "frames_out": run.frames_out,
                "data_frames": run.data_frames,
                "null_frames": run.null_frames,
                "reconnects": run.reconnects,
                "zero_point_replies": run.zero_point_replies,
                "path_exhausted_ticks": world.world.path_exhausted_ticks,
                "stall_reasons": list(run.stall_reasons),
                "end_reason": run.end_reason,
            }
        )


_LAST_RUN_STATS: dict[str, Any] = {}


def last_run_stats() -> dict[str, Any]:
    """Frame counters of the most recent run in this process (for reports and tests)."""
    return dict(_LAST_RUN_STATS)


def run_laps(
    url: str,
    laps: int = 1,
    seed: int = 0,
    traffic: str = "udacity",
    map_path: Path | str | None = None,
    ticks_per_cycle: int = 1,
    realtime: bool = False,
    trace_path: Path | str | None = None,
    max_wall_s: float | None = None,
    *,
    options: ClientOptions | None = None,
    sim: MockSim | None = None,
) -> list[dict[str, Any]]:
    """Synchronous wrapper of run_laps_async (runs its own event loop)."""
    return asyncio.run(
        run_laps_async(
            url,
            laps,
            seed,
            traffic,
            map_path,
            ticks_per_cycle,
            realtime,
            trace_path,
            max_wall_s,
            options=options,
            sim=sim,
        )
    )
