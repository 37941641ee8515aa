"""One timer per connection that drops a peer which stopped reading.

A send to a reading peer returns at once (uvicorn only waits while its write buffer is above
the high-water mark), so the usual frame needs no timer. `asyncio.timeout` around every send
made and cancelled a timer per frame: about 5 us of the event loop's time a frame. Here the
pump marks when a send starts and ends (a clock read), and one periodic check cancels the
pump's task once a send has waited `timeout_s`: the peer is dropped between `timeout_s` and
`timeout_s * (1 + 1 / CHECKS_PER_TIMEOUT)` after its send began.
"""

from __future__ import annotations

import asyncio

CHECKS_PER_TIMEOUT = 4


class SendWatchdog:
    """Watches the current task's sends (see the module docstring). Use `sending` around
    each send, and `close` when the connection ends."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.expired = False  # True once it has cancelled the task
        self._loop = asyncio.get_running_loop()
        task = asyncio.current_task()
        if task is None:
            raise RuntimeError("SendWatchdog needs a running task")
        self._task = task
        self._period_s = timeout_s / CHECKS_PER_TIMEOUT
        self._since: float | None = None
        self._handle = self._loop.call_later(self._period_s, self._check)

    def start(self) -> None:
        """A send begins."""
        self._since = self._loop.time()

    def done(self) -> None:
        """The send returned."""
        self._since = None

    def owns(self, error: asyncio.CancelledError) -> bool:
        """Whether `error` is this watchdog's cancellation (then the task is uncancelled, so
        the pump may return normally); any other cancellation must propagate."""
        if not self.expired:
            return False
        self._task.uncancel()
        return True

    def close(self) -> None:
        self._handle.cancel()

    def _check(self) -> None:
        since = self._since
        if since is not None and self._loop.time() - since >= self.timeout_s:
            self.expired = True
            self._task.cancel()
            return
        self._handle = self._loop.call_later(self._period_s, self._check)
