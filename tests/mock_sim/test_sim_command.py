"""`lanechange sim`: summary table, --json, clear one-line errors."""

from __future__ import annotations

import argparse
import json

import pytest

from lanechange.commands import sim as sim_command
from lanechange.errors import CliError


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sim_command.add_arguments(parser)
    return parser.parse_args(argv)


def test_unreachable_server_is_one_line_error() -> None:
    args = parse(["--url", "ws://127.0.0.1:9", "--connect-timeout", "0.3"])
    with pytest.raises(CliError, match="server not reachable") as info:
        sim_command.run(args)
    assert "\n" not in str(info.value)


def test_bad_options_are_one_line_errors(tmp_path) -> None:
    with pytest.raises(CliError, match="--laps"):
        sim_command.run(parse(["--laps", "0"]))
    with pytest.raises(CliError, match="cannot set up"):
        sim_command.run(parse(["--map", str(tmp_path / "missing.csv")]))
    with pytest.raises(CliError, match="unknown traffic"):
        sim_command.run(parse(["--traffic", "rush"]))
    with pytest.raises(SystemExit):
        parse(["--realtime", "--ticks-per-cycle", "3"])


@pytest.mark.slow
def test_one_lap_prints_a_table_and_writes_json(ref_server_factory, tmp_path, capsys) -> None:
    server = ref_server_factory()
    out = tmp_path / "laps.json"
    args = parse(
        [
            "--url",
            server.record.url,
            "--ticks-per-cycle",
            "10",
            "--json",
            str(out),
            "--max-wall",
            "120",
        ]
    )
    assert sim_command.run(args) == 0
    table = capsys.readouterr().out
    assert "lap" in table and "yes" in table
    laps = json.loads(out.read_text())["laps"]
    assert len(laps) == 1 and laps[0]["completed_lap"]
    assert set(laps[0]["incidents"]) == {
        "max_accel",
        "max_jerk",
        "speed_limit",
        "out_of_lane",
        "collision",
    }
