"""`lanechange bench --runs N`: medians over runs, and the values they were taken over."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lanechange import cli
from lanechange.bench_runs import median_figures, spread


def test_median_of_every_number_nested_and_first_run_for_the_rest() -> None:
    runs = [
        {"a": 1.0, "b": {"p50": 3.0, "p99": 9.0, "n": 10}, "name": "x", "ok": True, "l": [1]},
        {"a": 5.0, "b": {"p50": 1.0, "p99": 7.0, "n": 12}, "name": "y", "ok": False, "l": [2]},
        {"a": 2.0, "b": {"p50": 2.0, "p99": 8.0, "n": 11}, "name": "z", "ok": False, "l": [3]},
    ]
    got = median_figures(runs)
    assert got == {
        "a": 2.0,
        "b": {"p50": 2.0, "p99": 8.0, "n": 11},
        "name": "x",
        "ok": True,
        "l": [1],
    }
    assert spread(runs) == {
        "a": [1.0, 5.0, 2.0],
        "b.p50": [3.0, 1.0, 2.0],
        "b.p99": [9.0, 7.0, 8.0],
        "b.n": [10, 12, 11],
    }


def test_a_figure_missing_from_a_run_has_no_median() -> None:
    got = median_figures([{"a": 1.0, "b": 2.0}, {"a": 3.0, "b": None}])
    assert got == {"a": 2.0, "b": None}
    with pytest.raises(ValueError, match="at least one run"):
        median_figures([])


@pytest.mark.parametrize("bad", ["0", "-2", "three"])
def test_runs_must_be_a_positive_whole_number(bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["bench", "--runs", bad])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--runs" in err


def test_bench_runs_twice_and_reports_medians(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    assert (
        cli.main(["bench", "--only", "bridge_bench", "--quick", "--runs", "2", "--json", str(out)])
        == 0
    )
    figures = json.loads(out.read_text())
    assert figures["runs"] == 2
    values = figures["runs_values"]["bridge_work_ms.p99"]
    assert len(values) == 2
    assert figures["bridge_work_ms"]["p99"] == pytest.approx(sum(values) / 2, abs=1e-4)


def test_the_bench_samples_the_host_after_each_benchmark_and_warns_when_it_changed(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    import sys
    import types

    from lanechange import machine

    fake = types.ModuleType("fake_bench")
    fake.run = lambda quick: {"figure_s": 1.0}  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "lanechange.benchmarks.sim_bench", fake)
    monkeypatch.setitem(sys.modules, "lanechange.benchmarks.planner_bench", fake)
    # One sample for the machine block, then one after each of the 2 x 2 benchmark runs.
    samples = iter([12.0, 12.5, 22.0, 12.2, 12.4])
    monkeypatch.setattr(machine, "python_loop_ms", lambda *a, **k: next(samples))
    out = tmp_path / "bench.json"
    argv = ["bench", "--only", "sim_bench", "--only", "planner_bench", "--runs", "2"]
    assert cli.main([*argv, "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert figures["host_speed"] == {
        "python_loop_ms": [12.0, 12.5, 22.0, 12.2, 12.4],
        "slowest_over_fastest": 1.833,
        "steady": False,
    }
    assert figures["figure_s"] == 1.0  # the medians are unchanged by the samples
    err = capsys.readouterr().err
    assert "speed changed during the run (python_loop_ms 12.0 to 22.0 ms, 1.833x)" in err
