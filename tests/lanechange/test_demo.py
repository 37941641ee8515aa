"""`lanechange demo`, the README's main command: bridge + mock simulator over loopback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lanechange.cli import main


@pytest.mark.slow
def test_demo_drives_a_lap_and_writes_the_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "summary.json"
    code = main(["demo", "--ticks-per-cycle", "5", "--json", str(out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "avg mph" in printed and f"JSON summary written to {out}" in printed
    summary = json.loads(out.read_text())
    assert summary["policy"] == "rule-based-dqn"
    (lap,) = summary["laps"]
    assert lap["completed_lap"] and lap["collisions"] == 0
    assert sum(lap["incidents"].values()) == 0


def test_demo_refuses_a_bad_map_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["demo", "--map", str(tmp_path / "missing.csv")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "missing.csv" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--laps", "0"], "--laps must be at least 1"),
        (["--ticks-per-cycle", "0"], "--ticks-per-cycle must be at least 1"),
        (["--traffic", "rush"], "unknown traffic profile 'rush'; choose from dense, udacity"),
    ],
)
def test_demo_refuses_bad_numbers_and_profiles_in_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["demo", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err
