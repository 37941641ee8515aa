"""End to end over loopback: uvicorn (BackgroundServer) and a websockets client that behaves like
the simulator (URL, no Origin, no compression, 1016-byte fragments, lock-step)."""

from __future__ import annotations

import asyncio
import json
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from bridge.samples import FIRST_FRAME, NULL_FRAME, telemetry_frame
from bridge.server import BackgroundServer, PortInUseError, bind_socket
from bridge.settings import BridgeSettings
from planner.messages import Control, Telemetry
from tests.bridge.helpers import FIXED_CONTROL_FRAME, MANUAL, FixedController

FRAGMENT = 1016  # websocket-sharp's FragmentLength
TIMEOUT_S = 10.0


def fragments(text: str, size: int = FRAGMENT) -> list[str]:
    return [text[i : i + size] for i in range(0, len(text), size)]


def sim_connect(server: BackgroundServer, **kwargs: Any) -> Any:
    """Connect the way websocket-sharp does: no Origin, no extensions, sim's user agent."""
    return connect(
        server.sim_url,
        compression=None,
        user_agent_header="websocket-sharp/1.0",
        open_timeout=TIMEOUT_S,
        **kwargs,
    )


async def exchange(ws: ClientConnection, text: str | list[str]) -> str:
    await ws.send(text if isinstance(text, str) else iter(text))
    reply = await asyncio.wait_for(ws.recv(), TIMEOUT_S)
    assert isinstance(reply, str)
    return reply


def get(server: BackgroundServer, path: str, headers: dict[str, str] | None = None) -> Any:
    request = urllib.request.Request(server.http_url + path, headers=headers or {})
    with urllib.request.urlopen(request, timeout=TIMEOUT_S) as response:
        return response.status, json.loads(response.read())


def wait_until(predicate: Any, timeout_s: float = TIMEOUT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.fixture(scope="module")
def server() -> Iterator[BackgroundServer]:
    with BackgroundServer(BridgeSettings(port=0, max_connections=4), FixedController) as running:
        yield running


def test_urls_and_port(server: BackgroundServer) -> None:
    assert server.port > 0
    assert server.url == f"ws://127.0.0.1:{server.port}"
    assert server.sim_url.endswith("/socket.io/?EIO=4&transport=websocket")


def test_simulator_style_session(server: BackgroundServer) -> None:
    async def run() -> None:
        async with sim_connect(server) as ws:
            # Connect-time sequence of PROTOCOL.md §2: first frame (< 1016 bytes), then a ping.
            assert await exchange(ws, fragments(FIRST_FRAME)) == FIXED_CONTROL_FRAME
            assert await exchange(ws, "2") == "3"
            assert await exchange(ws, NULL_FRAME) == MANUAL
            big = telemetry_frame(path_points=200)
            assert len(fragments(big)) >= 4
            for _ in range(50):  # lock-step: one reply per frame, in order
                assert await exchange(ws, fragments(big)) == FIXED_CONTROL_FRAME
                assert await exchange(ws, NULL_FRAME) == MANUAL
            assert await exchange(ws, '42["telemetry",{"x":NaN}]') == MANUAL
            # Nothing unsolicited: after the last reply the server stays silent.
            with pytest.raises(TimeoutError):
                await asyncio.wait_for(ws.recv(), 0.3)

    asyncio.run(run())


def test_ignored_frames_get_no_reply_and_keep_the_connection(server: BackgroundServer) -> None:
    async def run() -> None:
        async with sim_connect(server) as ws:
            for text in ("40", "41", "3", "1", "", '43["x"]'):
                await ws.send(text)
            await ws.send(b"\x00binary")
            # The next answer is the ping's: the frames above produced none.
            assert await exchange(ws, "2") == "3"
            assert await exchange(ws, FIRST_FRAME) == FIXED_CONTROL_FRAME

    asyncio.run(run())


def test_fragments_with_a_ping_between_them(server: BackgroundServer) -> None:
    async def run() -> None:
        async with sim_connect(server) as ws:
            text = telemetry_frame(path_points=100)
            parts = fragments(text)
            assert len(parts) >= 3
            protocol = ws.protocol
            protocol.send_text(parts[0].encode(), fin=False)
            protocol.send_ping(b"between")
            for part in parts[1:-1]:
                protocol.send_continuation(part.encode(), fin=False)
            protocol.send_continuation(parts[-1].encode(), fin=True)
            ws.transport.write(b"".join(protocol.data_to_send()))
            reply = await asyncio.wait_for(ws.recv(), TIMEOUT_S)
            assert reply == FIXED_CONTROL_FRAME
            assert await exchange(ws, text) == reply  # same as unfragmented

    asyncio.run(run())


def test_healthz_json(server: BackgroundServer) -> None:
    _, before = get(server, "/healthz")

    async def run() -> None:
        async with sim_connect(server) as ws:
            assert await exchange(ws, FIRST_FRAME) == FIXED_CONTROL_FRAME
            assert await exchange(ws, NULL_FRAME) == MANUAL
            assert await exchange(ws, "2") == "3"
            assert await exchange(ws, '42["telemetry",{}]') == MANUAL
            status, during = await asyncio.to_thread(get, server, "/healthz")
            assert status == 200 and during["open_connections"] == 1

    asyncio.run(run())
    assert wait_until(lambda: get(server, "/healthz")[1]["open_connections"] == 0)
    status, after = get(server, "/healthz")
    assert status == 200 and after["status"] == "ok"
    assert after["frames_answered"] - before["frames_answered"] == 3
    assert after["controls_sent"] - before["controls_sent"] == 1
    assert after["null_frames"] - before["null_frames"] == 1
    assert after["pings"] - before["pings"] == 1
    assert after["invalid_frames"] - before["invalid_frames"] == 1
    assert after["invalid_by_reason"].get("missing:x", 0) >= 1
    assert after["connections_total"] - before["connections_total"] == 1


def test_other_paths_404(server: BackgroundServer) -> None:
    with pytest.raises(urllib.error.HTTPError) as caught:
        get(server, "/socket.io/?EIO=4&transport=polling")
    assert caught.value.code == 404


def test_origin_is_refused(server: BackgroundServer) -> None:
    async def run() -> None:
        with pytest.raises(InvalidStatus) as caught:
            async with sim_connect(server, origin="http://evil.example"):
                pass
        assert caught.value.response.status_code == 403

    before = server.app.refused["origin"]
    asyncio.run(run())
    with pytest.raises(urllib.error.HTTPError) as http_caught:
        get(server, "/healthz", {"Origin": "http://evil.example"})
    assert http_caught.value.code == 403
    assert server.app.refused["origin"] == before + 2


def test_allowed_origin_is_accepted() -> None:
    settings = BridgeSettings(port=0, allowed_origins=("http://localhost:8000",))

    async def run(server: BackgroundServer) -> None:
        async with sim_connect(server, origin="http://localhost:8000") as ws:
            assert await exchange(ws, "2") == "3"
        with pytest.raises(InvalidStatus):
            async with sim_connect(server, origin="http://localhost:8001"):
                pass

    with BackgroundServer(settings, FixedController) as server:
        asyncio.run(run(server))


def test_oversize_message_closes_1009_and_exact_limit_passes() -> None:
    settings = BridgeSettings(port=0, max_message_bytes=4096)

    async def run(server: BackgroundServer) -> None:
        async with sim_connect(server) as ws:
            exact = "42" + " " * (4096 - 2)
            assert await exchange(ws, fragments(exact)) == MANUAL
            await ws.send(fragments("42" + " " * 4096))
            with pytest.raises(ConnectionClosed) as caught:
                await asyncio.wait_for(ws.recv(), TIMEOUT_S)
            assert caught.value.rcvd is not None and caught.value.rcvd.code == 1009
        async with sim_connect(server) as ws:  # the server still answers
            assert await exchange(ws, FIRST_FRAME) == FIXED_CONTROL_FRAME

    with BackgroundServer(settings, FixedController) as server:
        asyncio.run(run(server))


def test_connection_cap_gives_503() -> None:
    settings = BridgeSettings(port=0, max_connections=2)

    async def run(server: BackgroundServer) -> None:
        async with sim_connect(server) as a, sim_connect(server) as b:
            assert await exchange(a, "2") == "3" and await exchange(b, "2") == "3"
            with pytest.raises(InvalidStatus) as caught:
                async with sim_connect(server):
                    pass
            assert caught.value.response.status_code == 503
            assert await exchange(a, FIRST_FRAME) == FIXED_CONTROL_FRAME  # others unaffected
        assert await asyncio.to_thread(wait_until, lambda: server.app.open_connections == 0)
        async with sim_connect(server) as c:
            assert await exchange(c, "2") == "3"

    with BackgroundServer(settings, FixedController) as server:
        asyncio.run(run(server))
        assert server.app.refused["capacity"] == 1


def test_disconnect_mid_frame_100_times_leaks_nothing(server: BackgroundServer) -> None:
    parts = fragments(telemetry_frame(path_points=100))

    async def run() -> None:
        for i in range(100):
            async with sim_connect(server) as ws:
                assert await exchange(ws, parts) == FIXED_CONTROL_FRAME
                ws.protocol.send_text(parts[0].encode(), fin=False)
                if i % 2:
                    ws.protocol.send_continuation(parts[1].encode(), fin=False)
                ws.transport.write(b"".join(ws.protocol.data_to_send()))
                ws.transport.abort()  # TCP drop mid-message, no close frame

    before = server.app.connections_total
    asyncio.run(run())
    assert server.app.connections_total == before + 100
    assert wait_until(lambda: get(server, "/healthz")[1]["open_connections"] == 0)
    server_state = server._server.server_state  # type: ignore[union-attr]
    assert wait_until(lambda: len(server_state.connections) == 0)


def test_slow_controller_in_thread_does_not_stall_others() -> None:
    started, release = threading.Event(), threading.Event()

    class Blocking:
        def on_telemetry(self, telemetry: Telemetry) -> Control:
            if telemetry.x_m == 1.0:
                started.set()
                assert release.wait(TIMEOUT_S)
            return Control((1.0,), (2.0,))

    settings = BridgeSettings(port=0, controller_in_thread=True)

    async def run(server: BackgroundServer) -> None:
        async with sim_connect(server) as slow, sim_connect(server) as fast:
            await slow.send(telemetry_frame(x=1.0))
            assert await asyncio.to_thread(started.wait, TIMEOUT_S)
            # While the slow controller blocks (up to TIMEOUT_S), the other connection is
            # served well within half that; inline on the event loop it would not be.
            await fast.send(FIRST_FRAME)
            reply = await asyncio.wait_for(fast.recv(), TIMEOUT_S / 2)
            assert reply == '42["control",{"next_x":[1.0],"next_y":[2.0]}]'
            release.set()
            slow_reply = await asyncio.wait_for(slow.recv(), TIMEOUT_S)
            assert slow_reply == '42["control",{"next_x":[1.0],"next_y":[2.0]}]'

    with BackgroundServer(settings, Blocking) as server:
        asyncio.run(run(server))


def test_port_in_use_is_a_clear_error(server: BackgroundServer) -> None:
    with pytest.raises(PortInUseError) as caught:
        bind_socket("127.0.0.1", server.port)
    assert f"port {server.port}" in str(caught.value) and "in use" in str(caught.value)
    started = time.monotonic()
    with pytest.raises(PortInUseError):
        BackgroundServer(BridgeSettings(port=server.port), FixedController).start()
    assert time.monotonic() - started < TIMEOUT_S


def test_shutdown_closes_clients() -> None:
    async def run(server: BackgroundServer) -> int | None:
        async with sim_connect(server) as ws:
            assert await exchange(ws, "2") == "3"
            await asyncio.to_thread(server.stop)
            with pytest.raises(ConnectionClosed) as caught:
                await asyncio.wait_for(ws.recv(), TIMEOUT_S)
            return caught.value.rcvd.code if caught.value.rcvd else None

    server = BackgroundServer(BridgeSettings(port=0), FixedController).start()
    try:
        assert asyncio.run(run(server)) == 1012
    finally:
        server.stop()


SERVE_SCRIPT = """
import logging, sys
logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
from bridge.server import run_server
from bridge.settings import BridgeSettings
from tests.bridge.helpers import FixedController
run_server(BridgeSettings(port=0), FixedController)
"""


def test_run_server_stops_cleanly_on_sigterm() -> None:
    root = Path(__file__).resolve().parents[2]
    process = subprocess.Popen(
        [sys.executable, "-c", SERVE_SCRIPT],
        cwd=root,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert process.stderr is not None
        line = process.stderr.readline()  # "bridge: listening on ws://127.0.0.1:PORT ..."
        match = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
        assert match, line
        port = int(match.group(1))

        async def run() -> int | None:
            async with connect(
                f"ws://127.0.0.1:{port}/socket.io/?EIO=4&transport=websocket", compression=None
            ) as ws:
                assert await exchange(ws, FIRST_FRAME) == FIXED_CONTROL_FRAME
                process.send_signal(signal.SIGTERM)
                with pytest.raises(ConnectionClosed) as caught:
                    await asyncio.wait_for(ws.recv(), TIMEOUT_S)
                return caught.value.rcvd.code if caught.value.rcvd else None

        assert asyncio.run(run()) == 1012
        assert process.wait(TIMEOUT_S) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_invalid_utf8_and_forged_length_close_only_that_connection(
    server: BackgroundServer,
) -> None:
    async def close_code(raw: bytes | None, text_bytes: bytes | None) -> int | None:
        async with sim_connect(server) as ws:
            if text_bytes is not None:
                ws.protocol.send_text(text_bytes)  # sans-I/O does not check outgoing UTF-8
                ws.transport.write(b"".join(ws.protocol.data_to_send()))
            if raw is not None:
                ws.transport.write(raw)
            with pytest.raises(ConnectionClosed) as caught:
                await asyncio.wait_for(ws.recv(), TIMEOUT_S)
            return caught.value.rcvd.code if caught.value.rcvd else None

    async def run() -> None:
        async with sim_connect(server) as bystander:
            assert await close_code(None, b'42["telemetry",\xff\xfe]') == 1007  # F02
            # F22: a masked text frame header declaring 2**63 - 1 bytes, then nothing.
            forged = bytes([0x81, 0x80 | 127]) + (2**63 - 1).to_bytes(8, "big") + b"\x00" * 4
            assert await close_code(forged, None) == 1009
            assert await exchange(bystander, FIRST_FRAME) == FIXED_CONTROL_FRAME

    asyncio.run(run())
