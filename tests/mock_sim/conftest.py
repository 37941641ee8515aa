"""A minimal reference server of the tests' own making, run in a background thread.

It answers like a correct server (control for data telemetry, manual for null, 3 for 2) and
holds lane 1 at a constant speed, counting consumed points from previous_path. A `behaviour`
callable can replace the reply to any data telemetry, to exercise the protocol checker.
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from websockets.asyncio.server import ServerConnection, serve

from mock_sim.driver import LaneKeeper
from mock_sim.track import load_track

Reply = Callable[[dict[str, Any], int], str | None]


@dataclass
class ServerRecord:
    url: str = ""
    connections: int = 0
    paths: list[str] = field(default_factory=list)
    headers: list[dict[str, str]] = field(default_factory=list)
    received: list[str] = field(default_factory=list)
    data_frames: int = 0
    null_frames: int = 0
    pings: int = 0
    controls_sent: list[tuple[list[float], list[float]]] = field(default_factory=list)


class RefServer:
    """Lane keeping at constant speed; `behaviour(telemetry, n)` may override reply n."""

    def __init__(self, map_path: Path | None, behaviour: Reply | None = None) -> None:
        self.keeper = LaneKeeper(load_track(map_path))
        self.behaviour = behaviour
        self.record = ServerRecord()
        self.close_after: int | None = None  # close the connection after this many data frames
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._main())

    async def _main(self) -> None:
        self._stop = asyncio.Event()
        async with serve(self._handler, "127.0.0.1", 0, compression=None) as server:
            port = server.sockets[0].getsockname()[1]
            self.record.url = f"ws://127.0.0.1:{port}"
            self._ready.set()
            await self._stop.wait()

    async def _handler(self, ws: ServerConnection) -> None:
        rec = self.record
        rec.connections += 1
        assert ws.request is not None
        rec.paths.append(ws.request.path)
        rec.headers.append({k.lower(): v for k, v in ws.request.headers.raw_items()})
        sent = 0
        consumed = 0
        async for message in ws:
            assert isinstance(message, str)
            rec.received.append(message[:80])
            if message == "2":
                rec.pings += 1
                await ws.send("3")
                continue
            if not message.startswith("42"):
                continue
            _, data = json.loads(message[2:])
            if data is None:
                rec.null_frames += 1
                await ws.send('42["manual",{}]')
                continue
            rec.data_frames += 1
            if sent:
                consumed += sent - len(data["previous_path_x"])
            custom = self.behaviour(data, rec.data_frames) if self.behaviour else None
            if custom is not None:
                sent = 0
                await ws.send(custom)
            else:
                xs, ys = self.keeper.points(consumed)
                sent = len(xs)
                rec.controls_sent.append((xs, ys))
                payload = json.dumps(["control", {"next_x": xs, "next_y": ys}], allow_nan=False)
                await ws.send("42" + payload)
            if self.close_after is not None and rec.data_frames == self.close_after:
                self.close_after = None
                await ws.close()
                return

    def start(self) -> RefServer:
        self._thread.start()
        assert self._ready.wait(10), "reference server did not start"
        return self

    def stop(self) -> None:
        if self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)


@pytest.fixture
def ref_server_factory() -> Iterator[Callable[..., RefServer]]:
    servers: list[RefServer] = []

    def make(map_path: Path | None = None, behaviour: Reply | None = None) -> RefServer:
        server = RefServer(map_path, behaviour).start()
        servers.append(server)
        return server

    yield make
    for server in servers:
        server.stop()
