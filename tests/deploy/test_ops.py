"""Operations (issue 6, item 6): a log line per decision, a periodic summary, /healthz figures."""

from __future__ import annotations

import json
import logging
import urllib.request
from dataclasses import dataclass
from typing import Any

import pytest

from bridge.ops import OpsController, OpsMonitor, percentile
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from planner.actions import Action
from planner.lane_controller import Decision
from planner.messages import Control, Telemetry

CONTROL = Control(next_x=(1.0, 2.0), next_y=(3.0, 4.0))


def telemetry(speed_mph: float = 47.25) -> Telemetry:
    return Telemetry.model_validate(
        {
            "x": 909.48,
            "y": 1128.67,
            "yaw": 0.0,
            "speed": speed_mph,
            "s": 124.83,
            "d": 6.16,
            "previous_path_x": [],
            "previous_path_y": [],
            "end_path_s": 0,
            "end_path_d": 0,
            "sensor_fusion": [],
        }
    )


@dataclass
class ScriptedDecider:
    """A controller that makes the decision it is told to on the next frame."""

    next_decision: Decision | None = None
    last_decision: Decision | None = None
    fail: bool = False

    def on_telemetry(self, t: Telemetry) -> Control:
        if self.next_decision is not None:
            self.last_decision, self.next_decision = self.next_decision, None
        if self.fail:
            raise RuntimeError("controller broke")
        return CONTROL


VETOED = Decision(
    sim_time_s=123.4,
    lane=1,
    action_asked=Action.LEFT,
    action_taken=Action.KEEP,
    illegal=False,
    vetoed=True,
    veto_reason="car behind in lane 0 too close (6.2 m)",
)
CHANGED = Decision(
    sim_time_s=124.4,
    lane=1,
    action_asked=Action.RIGHT,
    action_taken=Action.RIGHT,
    illegal=False,
    vetoed=False,
    target_lane=2,
)
KEPT = Decision(
    sim_time_s=125.4,
    lane=2,
    action_asked=Action.KEEP,
    action_taken=Action.KEEP,
    illegal=False,
    vetoed=False,
)


def ops_lines(caplog: pytest.LogCaptureFixture, prefix: str) -> list[str]:
    return [
        r.getMessage()
        for r in caplog.records
        if r.name == "bridge.ops" and r.getMessage().startswith(prefix)
    ]


def test_one_info_line_per_decision_with_its_fields(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="bridge.ops")
    monitor = OpsMonitor(summary_every_s=None)
    inner = ScriptedDecider()
    controller = monitor.wrap(lambda: inner)()
    inner.next_decision = VETOED
    assert controller.on_telemetry(telemetry(47.25)) is CONTROL
    for _ in range(3):  # no new decision: no new line
        controller.on_telemetry(telemetry())
    inner.next_decision = CHANGED
    controller.on_telemetry(telemetry(49.0))
    lines = ops_lines(caplog, "decision")
    assert len(lines) == 2
    first, second = lines
    assert "t=123.40s" in first and "lane=1" in first
    assert "asked=LEFT" in first and "taken=KEEP" in first and "speed=47.2mph" in first
    assert 'veto_reason="car behind in lane 0 too close (6.2 m)"' in first
    assert "asked=RIGHT taken=RIGHT" in second and "veto_reason=-" in second
    assert all(r.levelno == logging.INFO for r in caplog.records if r.name == "bridge.ops")
    assert (monitor.decisions, monitor.vetoes, monitor.lane_changes, monitor.frames) == (2, 1, 1, 5)


def test_a_decision_made_before_wrapping_is_not_logged_again(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="bridge.ops")
    inner = ScriptedDecider(last_decision=KEPT)
    controller = OpsController(inner, OpsMonitor(summary_every_s=None))
    controller.on_telemetry(telemetry())
    assert ops_lines(caplog, "decision") == []


def test_summary_every_n_decisions_has_counts_and_latency(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="bridge.ops")
    monitor = OpsMonitor(summary_every_s=None, summary_every_decisions=3)
    inner = ScriptedDecider()
    controller = monitor.wrap(lambda: inner)()
    for decision in (VETOED, CHANGED, KEPT, KEPT, KEPT):
        inner.next_decision = decision
        controller.on_telemetry(telemetry())
    summaries = ops_lines(caplog, "summary")
    assert len(summaries) == 1  # after the 3rd decision; the 5th is not yet 3 more
    line = summaries[0]
    assert "3 decisions, 1 lane changes, 1 vetoes" in line
    assert "3 frames" in line and "p50" in line and "p99" in line and " ms" in line


def test_summary_every_period_of_wall_time(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="bridge.ops")
    now = [0.0]
    monitor = OpsMonitor(summary_every_s=30.0, clock=lambda: now[0])
    controller = monitor.wrap(ScriptedDecider)()
    controller.on_telemetry(telemetry())
    now[0] = 29.9
    controller.on_telemetry(telemetry())
    assert ops_lines(caplog, "summary") == []
    now[0] = 30.0
    controller.on_telemetry(telemetry())
    now[0] = 45.0
    controller.on_telemetry(telemetry())
    now[0] = 60.5
    controller.on_telemetry(telemetry())
    summaries = ops_lines(caplog, "summary")
    assert len(summaries) == 2
    assert "3 frames" in summaries[0] and "5 frames" in summaries[1]


def test_controller_errors_pass_through_and_the_frame_still_counts() -> None:
    monitor = OpsMonitor(summary_every_s=None)
    controller = monitor.wrap(lambda: ScriptedDecider(next_decision=KEPT, fail=True))()
    with pytest.raises(RuntimeError, match="controller broke"):
        controller.on_telemetry(telemetry())
    health = monitor.health()
    assert health["controller_frames"] == 1 and health["decisions"] == 1
    assert health["last_frame_latency_ms"] is not None


class BrokenRecord:
    """A controller whose decision record cannot be read."""

    @property
    def last_decision(self) -> Any:
        raise ValueError("no record")

    def on_telemetry(self, t: Telemetry) -> Control:
        return CONTROL


def test_a_monitor_failure_never_costs_the_frame(caplog: pytest.LogCaptureFixture) -> None:
    monitor = OpsMonitor(summary_every_s=None)
    controller = OpsController.__new__(OpsController)  # skip the constructor's first read
    controller.inner, controller.monitor, controller._seen = BrokenRecord(), monitor, None
    assert controller.on_telemetry(telemetry()) is CONTROL
    assert controller.on_telemetry(telemetry()) is CONTROL
    errors = [r for r in caplog.records if "ops monitor error" in r.getMessage()]
    assert len(errors) == 1  # logged once, not per frame


def test_percentile_nearest_rank() -> None:
    values = [float(v) for v in range(1, 101)]
    assert percentile(values, 50) == 50.0
    assert percentile(values, 99) == 99.0
    assert percentile(values, 100) == 100.0
    assert percentile([7.0], 99) == 7.0
    assert percentile([], 50) is None


def test_healthz_over_the_bridge_reports_decisions_vetoes_and_latency(
    caplog: pytest.LogCaptureFixture,
) -> None:
    from agent.rollout import make_controller
    from mock_sim.client import ClientOptions, run_laps

    caplog.set_level(logging.INFO, logger="bridge.ops")
    monitor = OpsMonitor(summary_every_s=None)
    factory = monitor.wrap(lambda: make_controller("random", seed=3))
    with BackgroundServer(BridgeSettings(port=0), factory, health_extras=[monitor.health]) as srv:
        with urllib.request.urlopen(srv.http_url + "/healthz", timeout=5) as reply:
            before = json.load(reply)
        run_laps(
            srv.url,
            laps=1,
            ticks_per_cycle=10,
            options=ClientOptions(max_sim_s_per_lap=30.0, log=lambda line: None),
        )
        with urllib.request.urlopen(srv.http_url + "/healthz", timeout=5) as reply:
            after = json.load(reply)
    assert before["decisions"] == 0 and before["last_frame_latency_ms"] is None
    assert after["status"] == "ok"
    decision_lines = ops_lines(caplog, "decision")
    assert after["decisions"] == len(decision_lines) >= 10
    assert after["vetoes"] == sum(1 for line in decision_lines if "veto_reason=-" not in line) - (
        sum(1 for line in decision_lines if "no lane to the" in line)
    )
    assert after["lane_changes"] == sum(
        1 for line in decision_lines if "taken=LEFT" in line or "taken=RIGHT" in line
    )
    assert after["controller_frames"] == after["data_frames"] > 0
    assert after["last_frame_latency_ms"] > 0
    assert 0 < after["frame_latency_p50_ms"] <= after["frame_latency_p99_ms"]
    assert after["last_decision"]["action_asked"] in ("KEEP", "LEFT", "RIGHT")
