"""The live view on the wire: the page and its assets over HTTP, frames over a websocket.

Routes (same app and port as the simulator's websocket, see bridge.app):
- `GET /` the page; `GET /view/view.js`, `/view/view.css` its assets, read from the package
  (bridge/static/); `GET /view/info` says whether this server is live or a replay.
- websocket `/view/ws`: the server pushes a `track` message (lane lines) and then `frame`
  messages (bridge.view); whatever the page sends is ignored (read-only).

Origins: a page's own requests carry no Origin (navigation, classic scripts, same-origin GET)
or its own (`http://` + the Host header). The view websocket accepts only the page's own
origin; the HTTP routes accept their own origin or none. The simulator's websocket keeps its
own, stricter rule (bridge.app: no Origin at all). On a loopback connection every view route
also needs a loopback Host (`host_allowed`: a guard against DNS rebinding).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Awaitable, Callable, Mapping
from functools import cache
from importlib import resources
from typing import Any

from bridge.view import ViewHub

Scope = dict[str, Any]
Message = dict[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]

VIEW_WS_PATH = "/view/ws"
VIEWER_STALL_S = 30.0  # a viewer whose socket accepts nothing for this long is dropped
ASSETS: Mapping[str, tuple[str, str]] = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/view/view.js": ("view.js", "text/javascript; charset=utf-8"),
    "/view/view.css": ("view.css", "text/css; charset=utf-8"),
}
_NO_STORE = [(b"cache-control", b"no-store")]


@cache
def asset(name: str) -> bytes:
    """A static file shipped in bridge/static/."""
    return resources.files("bridge").joinpath("static", name).read_bytes()


def _header(scope: Scope, name: bytes) -> list[str]:
    return [v.decode("latin-1") for k, v in scope.get("headers", ()) if k.lower() == name]


def own_origin(scope: Scope) -> set[str]:
    """The origins a page served by this request's host has."""
    hosts = _header(scope, b"host")
    if len(hosts) != 1:
        return set()
    return {f"http://{hosts[0]}", f"https://{hosts[0]}"}


LOOPBACK_HOSTS = frozenset({"localhost", "127.0.0.1", "[::1]", "::1"})


def _host_name(host_header: str) -> str:
    """The name in a Host header, without its port ("[::1]:4567" -> "[::1]")."""
    if host_header.startswith("["):
        return host_header[: host_header.find("]") + 1]
    return host_header.rsplit(":", 1)[0].lower()


def host_allowed(scope: Scope) -> bool:
    """DNS rebinding guard: a connection that arrived on loopback must name a loopback host,
    so a page from another site whose name was re-pointed at 127.0.0.1 (its Origin then
    matching its Host) cannot read the view. A connection on another address reached a server
    exposed on purpose (`--host 0.0.0.0`, docker) and may name any host."""
    server = scope.get("server")
    if not server or server[0] not in ("127.0.0.1", "::1"):
        return True
    hosts = _header(scope, b"host")
    return len(hosts) == 1 and _host_name(hosts[0]) in LOOPBACK_HOSTS


def same_origin(scope: Scope, *, allow_none: bool) -> bool:
    if not host_allowed(scope):
        return False
    origins = _header(scope, b"origin")
    if not origins:
        return allow_none
    return len(origins) == 1 and origins[0] in own_origin(scope)


async def respond(
    send: Send,
    status: int,
    body: bytes,
    content_type: str = "text/plain; charset=utf-8",
    *,
    head: bool = False,
    extra: list[tuple[bytes, bytes]] | None = None,
) -> None:
    headers = [
        (b"content-type", content_type.encode()),
        (b"content-length", str(len(body)).encode()),
        (b"x-content-type-options", b"nosniff"),
        *(extra or []),
    ]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": b"" if head else body})


def is_view_path(path: str) -> bool:
    return path in ASSETS or path.startswith("/view/")


async def serve_http(
    scope: Scope, send: Send, documents: Mapping[str, Callable[[], bytes]]
) -> None:
    """The page, its assets and the JSON `documents` (path -> body builder)."""
    path = scope.get("path", "")
    method = scope.get("method")
    if not same_origin(scope, allow_none=True):
        await respond(send, 403, b"origin not allowed\n")
        return
    if method not in ("GET", "HEAD"):
        await respond(send, 405, b"method not allowed: the view is read-only\n")
        return
    head = method == "HEAD"
    if path in ASSETS:
        name, kind = ASSETS[path]
        await respond(send, 200, asset(name), kind, head=head, extra=_NO_STORE)
    elif path in documents:
        body = documents[path]()
        await respond(send, 200, body, "application/json", head=head, extra=_NO_STORE)
    else:
        await respond(send, 404, b"not found\n")


async def refuse_websocket(scope: Scope, send: Send, status: int, text: str) -> None:
    """Refuse a websocket handshake with an HTTP status and a one-line body (the simulator's
    endpoint and the view's share it)."""
    if "websocket.http.response" in scope.get("extensions", {}):
        await send(
            {
                "type": "websocket.http.response.start",
                "status": status,
                "headers": [(b"content-type", b"text/plain; charset=utf-8")],
            }
        )
        await send({"type": "websocket.http.response.body", "body": text.encode()})
    else:  # servers without the denial-response extension answer 403
        await send({"type": "websocket.close", "code": 1008})


async def view_websocket(hub: ViewHub, scope: Scope, receive: Receive, send: Send) -> None:
    """One viewer: accept (own origin only), then send the track and the latest frames."""
    message = await receive()
    if message["type"] != "websocket.connect":
        return
    if not same_origin(scope, allow_none=False):
        await refuse_websocket(scope, send, 403, "the view accepts only its own page's origin\n")
        return
    viewer = hub.attach(asyncio.get_running_loop())
    if viewer is None:
        await refuse_websocket(scope, send, 503, "too many viewers\n")
        return
    reader = asyncio.create_task(_ignore_input(receive))
    try:
        await send({"type": "websocket.accept"})
        while not reader.done():
            if viewer.track_version != hub.track_version and hub.track_text is not None:
                viewer.track_version = hub.track_version
                await _send_text(send, hub.track_text)
                continue
            waiting = asyncio.create_task(viewer.next_frame())
            await asyncio.wait({waiting, reader}, return_when=asyncio.FIRST_COMPLETED)
            if not waiting.done():
                waiting.cancel()
                break
            await _send_text(send, waiting.result())
    except (OSError, TimeoutError):  # the viewer went away, or stopped reading for too long
        pass
    finally:
        hub.detach(viewer)
        reader.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await reader


async def _send_text(send: Send, text: str) -> None:
    await asyncio.wait_for(send({"type": "websocket.send", "text": text}), VIEWER_STALL_S)


async def _ignore_input(receive: Receive) -> None:
    while (await receive())["type"] != "websocket.disconnect":
        pass


def info_document(mode: str, **extra: Any) -> Callable[[], bytes]:
    body = json.dumps({"mode": mode, **extra}).encode()
    return lambda: body
