"""Typed settings of the bridge server, built once at the edge (CLI, tests) and passed down.

Defaults follow RELIABILITY.md §6-7: loopback only, no Origin allowed except none (the simulator
sends none, browsers always send one), 64 KiB messages (telemetry is 2-4 KB), a handful of
connections (one simulator needs one).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

DEFAULT_PORT = 4567


class BridgeSettings(BaseModel):
    """Everything the ASGI app and the uvicorn runner need."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    host: str = Field(default="127.0.0.1", min_length=1, description="address to bind")
    port: int = Field(default=DEFAULT_PORT, ge=0, le=65535, description="0 picks a free port")
    max_message_bytes: int = Field(
        default=64 * 1024, ge=1024, le=16 * 1024 * 1024, description="larger messages: close 1009"
    )
    max_connections: int = Field(
        default=4, ge=1, le=1024, description="open websockets; one more gets HTTP 503"
    )
    allowed_origins: tuple[str, ...] = Field(
        default=(),
        description="Origin header values accepted besides none; anything else gets HTTP 403",
    )
    allow_no_origin: bool = Field(default=True, description="accept requests without Origin")
    ping_interval_s: float | None = Field(
        default=20.0, gt=0, description="websocket-level keepalive ping (None: off)"
    )
    ping_timeout_s: float | None = Field(default=20.0, gt=0)
    send_timeout_s: float = Field(
        default=2.0, gt=0, description="a peer that stops reading for this long is dropped"
    )
    graceful_shutdown_s: int = Field(default=5, ge=1, description="wait for open connections")
    controller_in_thread: bool = Field(
        default=False,
        description=(
            "run each frame's session work in a worker thread so a slow controller cannot "
            "stall other connections (costs ~0.1 ms per frame); off: inline on the event loop"
        ),
    )
    uvicorn_log_level: str = Field(default="warning", description="level of uvicorn's loggers")
