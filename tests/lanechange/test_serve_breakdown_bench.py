"""The serve breakdown benchmark's arithmetic: stages that partition a round trip, and the
scheduler-floor ping-pong (its figures are printed by `lanechange bench`, never asserted)."""

from __future__ import annotations

import pytest

from lanechange.benchmarks import serve_breakdown_bench as bench


def stamps(received: float, work_done: float, sent: float, **stages_ms: float) -> dict[str, float]:
    return {"received": received, "work_done": work_done, "sent": sent, **stages_ms}


def test_the_stages_of_a_round_trip_add_up_to_it() -> None:
    # client sends at 10.000 s, server has the message at 10.0002, works 0.6 ms (decode 0.05,
    # controller 0.4 of which observe 0.2 and plan 0.15, encode 0.07), sends for 0.08 ms, and
    # the client holds the reply 0.1 ms later.
    mark = stamps(
        10.0002,
        10.0008,
        10.00088,
        decode=0.05,
        controller=0.4,
        encode=0.07,
        observe=0.2,
        plan=0.15,
    )
    row = bench._row(10.0, 10.00098, mark)
    assert row["rtt"] == pytest.approx(0.98)
    assert sum(row[stage] for stage in bench.STAGES) == pytest.approx(row["rtt"])
    assert row["to_server"] == pytest.approx(0.2)
    assert row["session_other"] == pytest.approx(0.6 - 0.05 - 0.4 - 0.07)
    assert row["send"] == pytest.approx(0.08) and row["back"] == pytest.approx(0.1)
    assert row["decide"] == 0.0  # not a decision frame


def test_the_summary_counts_decisions_and_the_slowest_frames() -> None:
    rows = []
    for i in range(200):
        decide = 1.0 if i % 50 == 0 else 0.0
        mark = stamps(0.0002, 0.0008 + decide / 1e3, 0.0009 + decide / 1e3, controller=0.4 + decide)
        mark["decide"] = decide
        rows.append(bench._row(0.0, 0.001 + decide / 1e3, mark))
    figures = bench._summary(rows, updates=3)
    assert figures["n"] == 200 and figures["decision_frames"] == 4 and figures["updates"] == 3
    assert figures["decide"]["p50"] == pytest.approx(1.0)  # over the frames that decided only
    shares = sum(figures[stage]["share"] for stage in bench.STAGES)
    assert shares == pytest.approx(1.0, abs=0.01)
    assert figures["slowest_1pct"]["rtt"] == pytest.approx(2.0)  # the two slowest: decisions


@pytest.mark.parametrize("work_ms", [bench.FLOOR_WORK_MS, bench.BRIDGE_FLOOR_WORK_MS])
def test_the_scheduler_floor_runs_a_lock_step_ping_pong(work_ms: float) -> None:
    figures = bench._floor(30, work_ms)
    assert figures["n"] == 30 and figures["work_ms"] == work_ms
    assert work_ms <= figures["p50"] <= figures["p99"]  # the echo's own work is in each trip
