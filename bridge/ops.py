"""Operations: one log line per decision, a periodic summary line, and figures for /healthz.

`OpsMonitor.wrap(factory)` returns a factory whose controllers are the original ones behind a
thin `OpsController`: it times each `on_telemetry` call and, when the controller's
`last_decision` record (planner.lane_controller.Decision, read by duck typing) is a new one,
logs it at info level on the `bridge.ops` logger:

    decision t=123.40s lane=1 asked=LEFT taken=KEEP speed=47.3mph veto_reason="..."

Every `summary_every_s` of wall time (or every `summary_every_decisions` decisions, when set)
it logs one summary line: decisions, lane changes, vetoes, frames and the controller's frame
latency p50/p99 over the last `window` frames. `health()` is a /healthz extra
(`create_app(..., health_extras=[monitor.health])`).

Frame latency here is the controller's time for one data frame (planner, and the learner under
`serve --train`); /healthz's `last_data_work_ms` adds the frame decoding and encoding around it.

Invariant: the wrapper changes no control and never raises on its own account; one monitor
counts over all connections of a server (the counters are guarded by a lock, since controllers
may run in worker threads).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from planner.controller import Controller, ControllerFactory
from planner.messages import Control, Telemetry

log = logging.getLogger("bridge.ops")

SUMMARY_EVERY_S = 30.0
LATENCY_WINDOW = 4096


def percentile(values: list[float], q: float) -> float | None:
    """The q-th percentile (0..100, nearest rank) of `values`, None when empty."""
    if not values:
        return None
    ordered = sorted(values)
    rank = max(1, min(len(ordered), math.ceil(q / 100.0 * len(ordered))))
    return ordered[rank - 1]


def _name(action: Any) -> str:
    return str(getattr(action, "name", action))


class OpsMonitor:
    """Counters, the latency window and the log lines, shared by every wrapped controller."""

    def __init__(
        self,
        *,
        summary_every_s: float | None = SUMMARY_EVERY_S,
        summary_every_decisions: int | None = None,
        window: int = LATENCY_WINDOW,
        clock: Callable[[], float] = time.monotonic,
        logger: logging.Logger = log,
    ) -> None:
        self.summary_every_s = summary_every_s
        self.summary_every_decisions = summary_every_decisions
        self.clock = clock
        self.log = logger
        self._lock = threading.Lock()
        self.frames = 0
        self.decisions = 0
        self.lane_changes = 0
        self.vetoes = 0
        self.illegal = 0
        self.controllers = 0
        self.last_frame_latency_ms: float | None = None
        self.last_decision: dict[str, Any] | None = None
        self.summaries = 0
        self._latencies_ms: deque[float] = deque(maxlen=window)
        self._last_summary_at = clock()
        self._decisions_at_summary = 0
        self._internal_errors = 0

    # ---- wrapping ------------------------------------------------------------------------
    def wrap(self, factory: ControllerFactory) -> ControllerFactory:
        """A factory making the same controllers, each behind an OpsController."""

        def make() -> Controller:
            controller = factory()
            with self._lock:
                self.controllers += 1
            return OpsController(controller, self)

        return make

    # ---- recording -----------------------------------------------------------------------
    def record(self, controller: Any, telemetry: Telemetry, latency_s: float, seen: Any) -> Any:
        """Count one frame; log a decision when `controller.last_decision` is not `seen`.
        Returns the decision record now current (the caller's next `seen`)."""
        decision = getattr(controller, "last_decision", None)
        line: str | None = None
        summary: str | None = None
        with self._lock:
            latency_ms = latency_s * 1e3
            self.frames += 1
            self.last_frame_latency_ms = latency_ms
            self._latencies_ms.append(latency_ms)
            if decision is not None and decision is not seen:
                line = self._count_decision(decision, telemetry)
            if self._summary_due():
                summary = self._summary_locked()
        if line is not None:
            self.log.info("%s", line)
        if summary is not None:
            self.log.info("%s", summary)
        return decision

    def _count_decision(self, decision: Any, telemetry: Telemetry) -> str:
        asked = getattr(decision, "action_asked", None)
        taken = getattr(decision, "action_taken", None)
        vetoed = bool(getattr(decision, "vetoed", False))
        illegal = bool(getattr(decision, "illegal", False))
        changed = taken is not None and _name(taken) != "KEEP"
        reason = str(getattr(decision, "veto_reason", "") or "")
        sim_time_s = float(getattr(decision, "sim_time_s", float("nan")))
        lane = getattr(decision, "lane", -1)
        self.decisions += 1
        self.lane_changes += int(changed)
        self.vetoes += int(vetoed)
        self.illegal += int(illegal)
        self.last_decision = {
            "sim_time_s": round(sim_time_s, 2),
            "lane": lane,
            "action_asked": _name(asked),
            "action_taken": _name(taken),
            "vetoed": vetoed,
            "illegal": illegal,
            "veto_reason": reason,
            "speed_mph": round(telemetry.speed_mph, 2),
        }
        shown = '"' + reason.replace('"', "'") + '"' if reason else "-"
        return (
            f"decision t={sim_time_s:.2f}s lane={lane} asked={_name(asked)} "
            f"taken={_name(taken)} speed={telemetry.speed_mph:.1f}mph veto_reason={shown}"
        )

    def _summary_due(self) -> bool:
        every_n = self.summary_every_decisions
        if every_n is not None and self.decisions - self._decisions_at_summary >= every_n:
            return True
        every_s = self.summary_every_s
        return every_s is not None and self.clock() - self._last_summary_at >= every_s

    def _summary_locked(self) -> str:
        self._last_summary_at = self.clock()
        self._decisions_at_summary = self.decisions
        self.summaries += 1
        window = list(self._latencies_ms)
        p50, p99 = percentile(window, 50), percentile(window, 99)
        return (
            f"summary: {self.decisions} decisions, {self.lane_changes} lane changes, "
            f"{self.vetoes} vetoes, {self.illegal} illegal, {self.frames} frames, "
            f"{self.controllers} connections; frame latency p50 {_ms(p50)} p99 {_ms(p99)} "
            f"(last {len(window)} frames)"
        )

    def summary(self) -> str:
        """Log (and return) a summary line now."""
        with self._lock:
            line = self._summary_locked()
        self.log.info("%s", line)
        return line

    def internal_error(self, error: Exception) -> None:
        with self._lock:
            self._internal_errors += 1
            first = self._internal_errors == 1
        if first:
            self.log.exception("ops monitor error (%s); frames still answered", error)

    # ---- figures -------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        """The /healthz extra."""
        with self._lock:
            window = list(self._latencies_ms)
            return {
                "decisions": self.decisions,
                "lane_changes": self.lane_changes,
                "vetoes": self.vetoes,
                "illegal_changes": self.illegal,
                "controller_frames": self.frames,
                "last_frame_latency_ms": _round(self.last_frame_latency_ms),
                "frame_latency_p50_ms": _round(percentile(window, 50)),
                "frame_latency_p99_ms": _round(percentile(window, 99)),
                "last_decision": dict(self.last_decision) if self.last_decision else None,
            }


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 3)


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f} ms"


class OpsController:
    """A controller behind the monitor: same controls, timed, decisions logged."""

    def __init__(self, inner: Controller, monitor: OpsMonitor) -> None:
        self.inner = inner
        self.monitor = monitor
        self._seen: Any = getattr(inner, "last_decision", None)

    @property
    def last_decision(self) -> Any:
        return getattr(self.inner, "last_decision", None)

    def on_telemetry(self, telemetry: Telemetry) -> Control:
        started = time.perf_counter()
        try:
            return self.inner.on_telemetry(telemetry)
        finally:
            elapsed = time.perf_counter() - started
            try:
                self._seen = self.monitor.record(self.inner, telemetry, elapsed, self._seen)
            except Exception as error:  # the monitor must never cost a frame
                self.monitor.internal_error(error)
