"""Run the bridge under uvicorn: blocking (`run_server`) or in a thread (`BackgroundServer`).

The websocket implementation is chosen deliberately (RELIABILITY.md §1.2, §6): uvicorn's
`websockets-sansio` (the maintained python-websockets protocol core; never `wsproto`, which has
no size cap, nor the deprecated legacy `websockets` one). With it: `ws_max_size` =
`max_message_bytes` (close 1009 above it, checked on the frame header before the payload is
read), permessage-deflate off (the simulator never asks for it; no decompression bombs),
keepalive pings, and the HTTP parser `h11`. The protocol class is `bridge.ws_protocol`'s
subclass of it, which leaves reading on while the app keeps up (uvicorn pauses and resumes
reading around every message: two system calls a lock-step frame). We bind the listening
socket ourselves so that a port in use is a clear `PortInUseError` at once, and so that port 0
yields a known free port.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import signal
import socket
import threading
import time
from collections.abc import Sequence
from types import FrameType, TracebackType

import uvicorn

from bridge.app import BridgeApp, HealthExtra, create_app
from bridge.settings import BridgeSettings
from bridge.view import ViewHub
from bridge.ws_protocol import LockstepWebSocketProtocol
from planner.controller import ControllerFactory

logger = logging.getLogger("bridge")

SIM_PATH = "/socket.io/?EIO=4&transport=websocket"


class BridgeStartError(RuntimeError):
    """The server could not start; the message is one line for the user."""


class PortInUseError(BridgeStartError):
    """Another process listens on the port."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(
            f"port {port} on {host} is already in use (another `lanechange serve`, or the C++ "
            f"starter, still running?): stop it or pass --port"
        )
        self.host = host
        self.port = port


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket on host:port (port 0: a free port), or `PortInUseError`."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        # Lets a restarted bridge rebind while old connections sit in TIME_WAIT; Linux still
        # refuses a second listener on the same port, which is what we want.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(128)
    except OSError as error:
        sock.close()
        if error.errno in (errno.EADDRINUSE, getattr(errno, "WSAEADDRINUSE", -1)):
            raise PortInUseError(host, port) from None
        raise BridgeStartError(
            f"cannot listen on {host}:{port}: {error.strerror or error}"
        ) from None
    sock.set_inheritable(True)
    return sock


def uvicorn_config(app: BridgeApp, settings: BridgeSettings) -> uvicorn.Config:
    """The uvicorn configuration the bridge runs with (see the module docstring)."""
    return uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        ws=LockstepWebSocketProtocol,
        http="h11",
        ws_max_size=settings.max_message_bytes,
        ws_per_message_deflate=False,
        ws_ping_interval=settings.ping_interval_s,
        ws_ping_timeout=settings.ping_timeout_s,
        lifespan="off",
        log_config=None,
        log_level=settings.uvicorn_log_level,
        access_log=False,
        server_header=False,
        # Backstop under the app's own cap (503 beyond max_connections): bounds HTTP junk too.
        limit_concurrency=settings.max_connections * 2 + 16,
        timeout_keep_alive=5,
        timeout_graceful_shutdown=settings.graceful_shutdown_s,
    )


def _bound_port(sock: socket.socket) -> int:
    return int(sock.getsockname()[1])


def _url_host(host: str) -> str:
    if host in ("0.0.0.0", ""):
        return "127.0.0.1"
    if host == "::":
        return "[::1]"
    return f"[{host}]" if ":" in host else host


class _Terminated(Exception):
    pass


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise _Terminated


def run_server(
    settings: BridgeSettings,
    controller_factory: ControllerFactory,
    *,
    health_extras: Sequence[HealthExtra] = (),
    view: ViewHub | None = None,
) -> None:
    """Serve until SIGINT (KeyboardInterrupt) or SIGTERM (normal return). Raises
    `PortInUseError` / `BridgeStartError` at once when it cannot listen."""
    sock = bind_socket(settings.host, settings.port)
    app = create_app(controller_factory, settings, health_extras=health_extras, view=view)
    server = uvicorn.Server(uvicorn_config(app, settings))
    port = _bound_port(sock)
    logger.info(
        "listening on ws://%s:%d (healthz: http://%s:%d/healthz); "
        "now start the simulator's Project 1",
        _url_host(settings.host),
        port,
        _url_host(settings.host),
        port,
    )
    if view is not None:
        logger.info("live view: http://%s:%d/", _url_host(settings.host), port)
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main else None
    try:
        # uvicorn handles SIGINT/SIGTERM gracefully, then re-raises the signal to our handler.
        server.run(sockets=[sock])
    except _Terminated:
        logger.info("stopped (SIGTERM)")
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)
        sock.close()


class BackgroundServer:
    """The bridge in a daemon thread, for demos, benchmarks and end-to-end tests.

        with BackgroundServer(BridgeSettings(port=0), factory) as server:
            connect(server.sim_url)  # ws://127.0.0.1:PORT/socket.io/?EIO=4&transport=websocket

    `start()` binds the socket first (so `.port` is known and a port in use raises
    `PortInUseError` synchronously) and returns once uvicorn accepts connections.
    `stop()` (or leaving the `with`) shuts down gracefully: open websockets get close 1012.
    `.app` is the `BridgeApp`, whose `health()` and `totals()` can be read in-process.
    """

    def __init__(
        self,
        settings: BridgeSettings | None,
        controller_factory: ControllerFactory,
        *,
        health_extras: Sequence[HealthExtra] = (),
        start_timeout_s: float = 10.0,
        view: ViewHub | None = None,
    ) -> None:
        self.settings = settings or BridgeSettings(port=0)
        self.app = create_app(
            controller_factory, self.settings, health_extras=health_extras, view=view
        )
        self._start_timeout_s = start_timeout_s
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None
        self._port: int | None = None
        self._error: BaseException | None = None

    # -- addresses ---------------------------------------------------------------------------

    @property
    def host(self) -> str:
        return self.settings.host

    @property
    def port(self) -> int:
        if self._port is None:
            raise RuntimeError("BackgroundServer is not started")
        return self._port

    @property
    def url(self) -> str:
        """`ws://HOST:PORT` (0.0.0.0 shown as 127.0.0.1)."""
        return f"ws://{_url_host(self.host)}:{self.port}"

    @property
    def sim_url(self) -> str:
        """The URL the real simulator dials, on this server's port."""
        return self.url + SIM_PATH

    @property
    def http_url(self) -> str:
        return f"http://{_url_host(self.host)}:{self.port}"

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> BackgroundServer:
        if self._thread is not None:
            raise RuntimeError("BackgroundServer already started")
        self._sock = bind_socket(self.settings.host, self.settings.port)
        self._port = _bound_port(self._sock)
        self._server = uvicorn.Server(uvicorn_config(self.app, self.settings))
        self._thread = threading.Thread(target=self._run, name=f"bridge-{self._port}", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + self._start_timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                raise BridgeStartError(
                    f"bridge did not start on port {self._port}: {self._error or 'timeout'}"
                )
            time.sleep(0.005)
        return self

    def _run(self) -> None:
        assert self._server is not None and self._sock is not None
        try:
            self._server.run(sockets=[self._sock])
        except BaseException as error:  # reported by start()/stop(), never lost silently
            self._error = error
            logger.error("background server stopped: %r", error)

    def stop(self, timeout_s: float | None = None) -> None:
        """Graceful shutdown; idempotent."""
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            wait = timeout_s if timeout_s is not None else self.settings.graceful_shutdown_s + 5
            self._thread.join(wait)
            if self._thread.is_alive() and self._server is not None:
                self._server.force_exit = True
                self._thread.join(2.0)
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
        self._thread = None

    def __enter__(self) -> BackgroundServer:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
