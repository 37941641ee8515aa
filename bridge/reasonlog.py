"""One log line per kind of problem, not per frame: the simulator can send hundreds of bad frames
a second and reconnect in a tight loop (RELIABILITY.md C9), so a log line per frame would drown
the one line the user needs.

Invariant: for each kind, the first occurrence is logged at once; later ones are counted and
reported at most once per `repeat_after_s` ("... (N more since)"). Messages are single lines,
payload excerpts are `repr`-escaped and truncated, and nothing here logs a traceback.
Thread-safe (sessions may run in worker threads). The number of kinds tracked is bounded.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

MAX_EXCERPT_CHARS = 120
MAX_KINDS = 512


def excerpt(text: str | bytes, limit: int = MAX_EXCERPT_CHARS) -> str:
    """A safe one-line excerpt: `repr` escapes control characters, newlines and lone surrogates."""
    head = text[:limit]
    suffix = f"... ({len(text)} chars)" if len(text) > limit else ""
    return repr(head) + suffix


class ReasonLog:
    """Rate-limited warnings keyed by a short kind (e.g. `invalid:missing:x`)."""

    def __init__(
        self,
        logger: logging.Logger,
        repeat_after_s: float = 60.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._logger = logger
        self._repeat_after_s = repeat_after_s
        self._clock = clock
        self._lock = threading.Lock()
        # kind -> [time of last line, occurrences suppressed since]
        self._state: dict[str, list[float]] = {}
        self.dropped_kinds = 0

    def warn(self, kind: str, message: str, level: int = logging.WARNING) -> bool:
        """Log `message` unless this kind was logged recently; True when a line was written."""
        now = self._clock()
        with self._lock:
            state = self._state.get(kind)
            if state is None:
                if len(self._state) >= MAX_KINDS:
                    self.dropped_kinds += 1
                    return False
                self._state[kind] = [now, 0.0]
                suppressed = 0
            elif now - state[0] >= self._repeat_after_s:
                suppressed = int(state[1])
                state[0], state[1] = now, 0.0
            else:
                state[1] += 1
                return False
        more = f" ({suppressed} more since)" if suppressed else ""
        self._logger.log(level, "%s%s", message.replace("\n", " "), more)
        return True
