"""Observers: how the planner (and the agent) tell a watcher what they see and decide.

A `Publisher` holds the callbacks subscribed to one object (a controller, a policy). The
publishing side passes a *builder*, never a snapshot: `publish(topic, build)` calls `build()`
only when somebody is subscribed, so nobody watching costs one attribute test and nothing
else. Snapshots are plain JSON-ready dicts (numbers, strings, lists), built by the publisher
in its own thread; an observer must be quick and must not keep references into the planner.

Invariant: publishing never raises and never changes what the publisher does; a failing
observer is logged once and unsubscribed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

log = logging.getLogger("planner.observer")

Snapshot = dict[str, Any]
Observer = Callable[[str, Snapshot], None]
"""observer(topic, snapshot): called in the publisher's thread, once per published event."""


class Publisher:
    """Subscribers of one publishing object. Copy-on-write, so subscribing from another thread
    while the planner publishes is safe."""

    __slots__ = ("_observers",)

    def __init__(self) -> None:
        self._observers: tuple[Observer, ...] = ()

    @property
    def watched(self) -> bool:
        """True when at least one observer is subscribed."""
        return bool(self._observers)

    def subscribe(self, observer: Observer) -> None:
        if observer not in self._observers:
            self._observers = (*self._observers, observer)

    def unsubscribe(self, observer: Observer) -> None:
        self._observers = tuple(o for o in self._observers if o != observer)

    def publish(self, topic: str, build: Callable[[], Snapshot]) -> None:
        """Build the snapshot once and hand it to every observer (nothing at all when none)."""
        observers = self._observers
        if not observers:
            return
        try:
            snapshot = build()
        except Exception:  # a broken snapshot must never cost the planner a frame
            log.exception("building the %r snapshot failed; observers unsubscribed", topic)
            self._observers = ()
            return
        for observer in observers:
            try:
                observer(topic, snapshot)
            except Exception:
                log.exception("observer of %r failed; unsubscribed", topic)
                self.unsubscribe(observer)
