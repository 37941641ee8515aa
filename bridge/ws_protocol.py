"""uvicorn's `websockets-sansio` protocol with reading left on while the app keeps up.

uvicorn pauses reading after every complete message and resumes it when the app takes the
message: two `epoll_ctl` system calls a frame, about 13 us of a lock-step round trip on the
2-vCPU machine (py-spy on the bridge bench's server). The simulator is lock-step (it sends
the next frame only after our answer), so the app is already waiting when a message arrives
and the pause protects nothing. Here reading pauses only when a message is still queued when
the next one completes (a client sending faster than we answer), exactly as uvicorn pauses
it: a flood is still bounded (at most two messages queued, plus one read's bytes in the
parser), and the size cap, pings and close handling are uvicorn's own.
"""

from __future__ import annotations

from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol


class LockstepWebSocketProtocol(WebSocketsSansIOProtocol):
    """`WebSocketsSansIOProtocol` that pauses reading only behind a backlog (module doc)."""

    def send_receive_event_to_app(self) -> None:
        if self.read_paused or not self.queue.empty():
            super().send_receive_event_to_app()  # a backlog: uvicorn's pause
            return
        # The app has taken every message: queue this one and keep reading. uvicorn pauses
        # unless `read_paused` is already set, so it is set for the call and cleared after
        # (nothing is paused, so `receive` has nothing to resume).
        self.read_paused = True
        try:
            super().send_receive_event_to_app()
        finally:
            self.read_paused = False
