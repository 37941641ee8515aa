"""The ASGI shell (raw ASGI, no framework): moves text between each websocket and its session.

- Websocket at ANY path (the simulator uses `/socket.io/?EIO=4&transport=websocket`). Fragment
  reassembly and the message-size cap (close 1009) are the websocket server's job (uvicorn with
  `websockets-sansio`, see `bridge.server`); this app only sees whole messages.
- `GET /healthz`: JSON with status, open connections and the frame counters.
- With a `ViewHub` (`view=`): the live view's page at `/`, its assets under `/view/` and its
  websocket at `/view/ws` (bridge.view_web; their own origin rule: the page's own origin).
- A request whose `Origin` header is not allowed (by default any Origin at all: the simulator
  sends none, a browser page always sends one) is refused with HTTP 403; a websocket beyond
  `max_connections` with HTTP 503. Both are cheap, because a refused simulator retries at once.

Invariant: per connection, frames are handled strictly one at a time in arrival order (the
simulator is lock-step), and every reply the session produces is sent before the next frame is
read. Controller work runs inline on the event loop by default: it is synchronous and takes well
under a millisecond, and one simulator means one connection. With
`BridgeSettings.controller_in_thread` each frame runs in a worker thread, so a slow controller
delays only its own connection (keepalive and other connections keep running).
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import Awaitable, Callable, Mapping, Sequence
from typing import Any

from bridge.protocol import BridgeSession, SessionCounters
from bridge.reasonlog import ReasonLog, excerpt
from bridge.send_watchdog import SendWatchdog
from bridge.settings import BridgeSettings
from bridge.view import ViewHub
from bridge.view_web import (
    VIEW_WS_PATH,
    info_document,
    is_view_path,
    refuse_websocket,
    serve_http,
    view_websocket,
)
from planner.controller import ControllerFactory

logger = logging.getLogger("bridge")

Scope = dict[str, Any]
Message = dict[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
HealthExtra = Callable[[], Mapping[str, Any]]
"""Adds keys to /healthz (called on each request, must be cheap and never raise)."""


class BridgeApp:
    """An ASGI 3 application; `create_app` builds one."""

    def __init__(
        self,
        controller_factory: ControllerFactory,
        settings: BridgeSettings,
        *,
        health_extras: Sequence[HealthExtra] = (),
        view: ViewHub | None = None,
    ) -> None:
        self.controller_factory = controller_factory
        self.settings = settings
        self.health_extras = list(health_extras)
        self.view = view
        self._view_documents = {"/view/info": info_document("live")}
        if view is not None:
            self.health_extras.append(view.health)
        self.reason_log = ReasonLog(logger)
        self.open_sessions: set[BridgeSession] = set()
        self.closed_totals = SessionCounters()
        self.connections_total = 0
        self.refused: dict[str, int] = {"origin": 0, "capacity": 0, "controller_factory": 0}
        self._allowed_origins = frozenset(settings.allowed_origins)

    # -- figures ---------------------------------------------------------------------------

    @property
    def open_connections(self) -> int:
        return len(self.open_sessions)

    def totals(self) -> SessionCounters:
        """Counters over all connections, open and closed."""
        total = SessionCounters()
        total.add(self.closed_totals)
        for session in list(self.open_sessions):
            try:
                total.add(session.counters)
            except RuntimeError:  # its Counter grew in a worker thread meanwhile: skip this poll
                continue
        return total

    def health(self) -> dict[str, Any]:
        """The /healthz document (also usable in-process)."""
        doc: dict[str, Any] = {
            "status": "ok",
            "open_connections": self.open_connections,
            "max_connections": self.settings.max_connections,
            "connections_total": self.connections_total,
            "refused": dict(self.refused),
        }
        doc.update(self.totals().as_dict())
        for extra in self.health_extras:
            try:
                doc.update(extra())
            except Exception as error:  # a broken extra must not break the health check
                self.reason_log.warn(
                    f"health_extra:{type(error).__name__}",
                    f"a /healthz extra failed ({type(error).__name__})",
                )
        return doc

    # -- ASGI ------------------------------------------------------------------------------

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if self.view is not None and kind in ("websocket", "http"):
            path = scope.get("path", "")
            if kind == "websocket" and path == VIEW_WS_PATH:
                await view_websocket(self.view, scope, receive, send)
                return
            if kind == "http" and is_view_path(path):
                await serve_http(scope, send, self._view_documents)
                return
        if kind == "websocket":
            await self._websocket(scope, receive, send)
        elif kind == "http":
            await self._http(scope, send)
        elif kind == "lifespan":
            await self._lifespan(receive, send)

    def _origin_allowed(self, scope: Scope) -> bool:
        origins = [value for name, value in scope.get("headers", ()) if name.lower() == b"origin"]
        if not origins:
            return self.settings.allow_no_origin
        return len(origins) == 1 and origins[0].decode("latin-1") in self._allowed_origins

    async def _lifespan(self, receive: Receive, send: Send) -> None:
        while True:
            message = await receive()
            if message["type"] == "lifespan.startup":
                await send({"type": "lifespan.startup.complete"})
            elif message["type"] == "lifespan.shutdown":
                await send({"type": "lifespan.shutdown.complete"})
                return

    async def _http(self, scope: Scope, send: Send) -> None:
        if not self._origin_allowed(scope):
            self.refused["origin"] += 1
            await _http_response(send, 403, b"origin not allowed\n")
            return
        if scope.get("path") != "/healthz":
            await _http_response(
                send, 404, b"not found: this server speaks websocket; see /healthz\n"
            )
            return
        if scope.get("method") not in ("GET", "HEAD"):
            await _http_response(send, 405, b"method not allowed\n", [(b"allow", b"GET, HEAD")])
            return
        body = json.dumps(self.health(), separators=(",", ":")).encode()
        await _http_response(
            send,
            200,
            body,
            [(b"content-type", b"application/json")],
            head=scope["method"] == "HEAD",
        )

    async def _websocket(self, scope: Scope, receive: Receive, send: Send) -> None:
        message = await receive()
        if message["type"] != "websocket.connect":
            return
        if not self._origin_allowed(scope):
            self.refused["origin"] += 1
            self.reason_log.warn(
                "refused:origin",
                "refused a websocket with an Origin header (a browser page?): 403",
            )
            await refuse_websocket(scope, send, 403, "origin not allowed\n")
            return
        if self.open_connections >= self.settings.max_connections:
            self.refused["capacity"] += 1
            self.reason_log.warn(
                "refused:capacity",
                f"refused a websocket: already {self.open_connections} open "
                f"(max_connections={self.settings.max_connections}): 503",
            )
            await refuse_websocket(scope, send, 503, "too many connections\n")
            return
        try:
            controller = self.controller_factory()
        except Exception as error:
            self.refused["controller_factory"] += 1
            self.reason_log.warn(
                f"factory:{type(error).__name__}",
                f"could not make a controller ({type(error).__name__}: {excerpt(str(error))}): 500",
                logging.ERROR,
            )
            await refuse_websocket(scope, send, 500, "controller unavailable\n")
            return
        session = BridgeSession(
            controller,
            reason_log=self.reason_log,
            max_frame_chars=self.settings.max_message_bytes,
        )
        self.open_sessions.add(session)
        self.connections_total += 1
        try:
            await send({"type": "websocket.accept"})
            await self._pump(session, receive, send)
        except OSError:  # uvicorn's ClientDisconnected: the peer went away mid-send
            pass
        finally:
            self.open_sessions.discard(session)
            self.closed_totals.add(session.counters)

    async def _pump(self, session: BridgeSession, receive: Receive, send: Send) -> None:
        in_thread = self.settings.controller_in_thread
        timeout_s = self.settings.send_timeout_s
        watchdog = SendWatchdog(timeout_s)  # one timer per connection (bridge.send_watchdog)
        try:
            while True:
                message = await receive()
                if message["type"] == "websocket.disconnect":
                    return
                if message["type"] != "websocket.receive":
                    continue
                text = message.get("text")
                if text is None:
                    replies = session.receive_bytes(message.get("bytes") or b"")
                elif in_thread:
                    replies = await asyncio.to_thread(session.receive_text, text)
                else:
                    replies = session.receive_text(text)
                for reply in replies:
                    watchdog.start()
                    try:
                        await send({"type": "websocket.send", "text": reply})
                    except asyncio.CancelledError as cancelled:
                        if not watchdog.owns(cancelled):
                            raise
                        self.reason_log.warn(
                            "send_timeout",
                            f"a client stopped reading for {timeout_s:g} s; dropped it",
                        )
                        return
                    watchdog.done()
        finally:
            watchdog.close()


async def _http_response(
    send: Send,
    status: int,
    body: bytes,
    headers: list[tuple[bytes, bytes]] | None = None,
    *,
    head: bool = False,
) -> None:
    all_headers = [(b"content-length", str(len(body)).encode()), *(headers or [])]
    if not any(name == b"content-type" for name, _ in all_headers):
        all_headers.append((b"content-type", b"text/plain; charset=utf-8"))
    await send({"type": "http.response.start", "status": status, "headers": all_headers})
    await send({"type": "http.response.body", "body": b"" if head else body})


def create_app(
    controller_factory: ControllerFactory,
    settings: BridgeSettings | None = None,
    *,
    health_extras: Sequence[HealthExtra] = (),
    view: ViewHub | None = None,
) -> BridgeApp:
    """The bridge's ASGI application: one controller (from the factory) per websocket; with
    `view`, also the live view (wrap the factory with `view.wrap` so it gets frames)."""
    return BridgeApp(
        controller_factory, settings or BridgeSettings(), health_extras=health_extras, view=view
    )
