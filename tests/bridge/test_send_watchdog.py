"""bridge.send_watchdog: a send that waits too long is cancelled, nothing else is; and over
loopback, a client that stops reading is dropped with the `send_timeout` reason."""

from __future__ import annotations

import asyncio
import logging
import time

import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from bridge.samples import telemetry_frame
from bridge.send_watchdog import CHECKS_PER_TIMEOUT, SendWatchdog
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from planner.messages import Control, Telemetry
from tests.bridge.helpers import ScriptedController


async def _guarded_send(watchdog: SendWatchdog, blocked: asyncio.Event) -> str:
    watchdog.start()
    try:
        await blocked.wait()
    except asyncio.CancelledError as cancelled:
        if not watchdog.owns(cancelled):
            raise
        return "expired"
    watchdog.done()
    return "sent"


def test_a_send_that_waits_past_the_timeout_is_cancelled_in_time() -> None:
    timeout_s = 0.2

    async def scenario() -> tuple[str, float, bool]:
        async def pump() -> tuple[str, float, bool]:
            watchdog = SendWatchdog(timeout_s)
            started = time.monotonic()
            outcome = await _guarded_send(watchdog, asyncio.Event())
            watchdog.close()
            current = asyncio.current_task()
            assert current is not None
            return outcome, time.monotonic() - started, current.cancelling() == 0

        return await asyncio.create_task(pump())

    outcome, waited_s, uncancelled = asyncio.run(scenario())
    assert outcome == "expired" and uncancelled
    assert timeout_s <= waited_s < timeout_s * (1 + 1 / CHECKS_PER_TIMEOUT) + 0.15


def test_sends_that_return_and_idle_waits_are_never_cancelled() -> None:
    async def pump() -> list[str]:
        watchdog = SendWatchdog(0.05)
        outcomes = []
        for _ in range(5):
            ready = asyncio.Event()
            ready.set()
            outcomes.append(await _guarded_send(watchdog, ready))
            await asyncio.sleep(0.03)  # waiting for the next frame is not a send
        watchdog.close()
        return outcomes

    assert asyncio.run(pump()) == ["sent"] * 5


def test_another_cancellation_propagates() -> None:
    async def scenario() -> None:
        async def pump() -> str:
            watchdog = SendWatchdog(10.0)
            try:
                return await _guarded_send(watchdog, asyncio.Event())
            finally:
                watchdog.close()

        task = asyncio.create_task(pump())
        await asyncio.sleep(0.01)
        task.cancel()  # server shutdown, say
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(scenario())


_BIG_REPLY = Control(
    next_x=tuple(1000.123456 + 0.4 * i for i in range(200)),
    next_y=tuple(1128.654321 + 0.01 * i for i in range(200)),
)


def _big_reply(telemetry: Telemetry) -> Control:
    return _BIG_REPLY


@pytest.mark.slow
def test_a_client_that_stops_reading_is_dropped(caplog: pytest.LogCaptureFixture) -> None:
    """The client sends frames and never reads the answers; once the socket buffers are full
    the server's send waits, and after send_timeout_s the connection is dropped."""
    settings = BridgeSettings(port=0, send_timeout_s=0.3, ping_interval_s=None)
    frame = telemetry_frame(path_points=47)

    def dropped() -> bool:
        return any("stopped reading for 0.3 s" in r.getMessage() for r in caplog.records)

    async def flood(url: str) -> None:
        deadline = time.monotonic() + 20.0
        ws = await connect(url, compression=None, max_queue=1)
        try:
            while time.monotonic() < deadline and not dropped():
                try:
                    await asyncio.wait_for(ws.send(frame), 0.5)
                except TimeoutError:
                    await asyncio.sleep(0.05)  # our own send is blocked: the server stalled
                except ConnectionClosed:
                    break
        finally:
            ws.transport.abort()  # no closing handshake: this client reads nothing

    with (
        caplog.at_level(logging.WARNING, logger="bridge"),
        BackgroundServer(settings, lambda: ScriptedController(_big_reply)) as server,
    ):
        asyncio.run(flood(server.sim_url))
        assert dropped()
        for _ in range(100):  # the session closes just after the warning
            if server.app.open_connections == 0:
                break
            time.sleep(0.01)
        assert server.app.open_connections == 0
