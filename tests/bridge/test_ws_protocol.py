"""bridge.ws_protocol: reading stays on in lock-step and pauses behind a backlog.

The protocol is driven directly (no socket): a fake transport counts the pauses and resumes,
and a sans-IO websockets client makes the bytes a simulator would send, in 1016-byte
fragments. The ASGI app takes a message only when the test lets it.
"""

from __future__ import annotations

import asyncio
from typing import Any

import uvicorn
from uvicorn.server import ServerState
from websockets.client import ClientProtocol
from websockets.frames import Frame, Opcode
from websockets.uri import parse_uri

from bridge.server import SIM_PATH
from bridge.ws_protocol import LockstepWebSocketProtocol

FRAGMENT = 1016


class FakeTransport(asyncio.Transport):
    """Records what the protocol writes and how often it pauses and resumes reading."""

    def __init__(self) -> None:
        super().__init__()
        self.written = bytearray()
        self.pauses = 0
        self.resumes = 0
        self.reading = True
        self.closed = False

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        return {"sockname": ("127.0.0.1", 4567), "peername": ("127.0.0.1", 50000)}.get(
            name, default
        )

    def write(self, data: bytes | bytearray | memoryview) -> None:
        self.written += data

    def pause_reading(self) -> None:
        self.pauses += 1
        self.reading = False

    def resume_reading(self) -> None:
        self.resumes += 1
        self.reading = True

    def is_reading(self) -> bool:
        return self.reading

    def is_closing(self) -> bool:
        return self.closed

    def close(self) -> None:
        self.closed = True


class GatedApp:
    """Accepts the websocket, then takes one message each time `allow` is released, and
    answers it (lock-step, as bridge.app does)."""

    def __init__(self) -> None:
        self.allow = asyncio.Semaphore(0)
        self.taken: list[str] = []

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        assert (await receive())["type"] == "websocket.connect"
        await send({"type": "websocket.accept"})
        while True:
            await self.allow.acquire()
            message = await receive()
            if message["type"] != "websocket.receive":
                return
            self.taken.append(message["text"])
            await send({"type": "websocket.send", "text": "ok"})


def _text_frames(client: ClientProtocol, text: str) -> bytes:
    """One text message as the simulator sends it: FRAGMENT-sized frames, masked."""
    parts = [text[i : i + FRAGMENT] for i in range(0, len(text), FRAGMENT)]
    for k, part in enumerate(parts):
        opcode = Opcode.TEXT if k == 0 else Opcode.CONT
        client.send_frame(Frame(opcode, part.encode(), fin=k == len(parts) - 1))
    return b"".join(client.data_to_send())


async def _connected() -> tuple[LockstepWebSocketProtocol, FakeTransport, ClientProtocol, GatedApp]:
    app = GatedApp()
    config = uvicorn.Config(app, ws=LockstepWebSocketProtocol, lifespan="off", log_config=None)
    config.load()
    protocol = LockstepWebSocketProtocol(config, ServerState(), {}, asyncio.get_running_loop())
    transport = FakeTransport()
    protocol.connection_made(transport)
    client = ClientProtocol(parse_uri("ws://127.0.0.1:4567" + SIM_PATH))
    client.send_request(client.connect())
    protocol.data_received(b"".join(client.data_to_send()))
    for _ in range(20):  # the app's task accepts
        await asyncio.sleep(0)
    assert transport.written.startswith(b"HTTP/1.1 101")
    return protocol, transport, client, app


async def _settle() -> None:
    for _ in range(20):
        await asyncio.sleep(0)


def test_lockstep_never_pauses_reading() -> None:
    async def scenario() -> None:
        protocol, transport, client, app = await _connected()
        frame = "x" * 2500  # three fragments, as a telemetry frame arrives
        for i in range(30):
            app.allow.release()  # the app is waiting before the frame arrives
            await _settle()
            protocol.data_received(_text_frames(client, f"{i}:{frame}"))
            await _settle()
            assert transport.reading
        assert [t.split(":")[0] for t in app.taken] == [str(i) for i in range(30)]
        assert (transport.pauses, transport.resumes) == (0, 0)

    asyncio.run(scenario())


def test_backlog_pauses_reading_then_resumes_when_drained() -> None:
    async def scenario() -> None:
        protocol, transport, client, app = await _connected()
        # Five messages while the app takes none: the first is queued with reading on, the
        # second finds it queued and pauses reading, as uvicorn's own protocol does.
        for i in range(5):
            protocol.data_received(_text_frames(client, f"m{i}"))
        assert transport.pauses == 1 and not transport.reading
        assert protocol.queue.qsize() == 5
        for _ in range(4):
            app.allow.release()
            await _settle()
        assert not transport.reading  # one message still queued
        app.allow.release()
        await _settle()
        assert transport.reading and transport.resumes == 1
        assert app.taken == [f"m{i}" for i in range(5)]
        # Back in lock-step: no more pauses.
        app.allow.release()
        await _settle()
        protocol.data_received(_text_frames(client, "m5"))
        await _settle()
        assert transport.pauses == 1 and app.taken[-1] == "m5"

    asyncio.run(scenario())
