"""Options from LANECHANGE_<COMMAND>_<OPTION> and a TOML config file, with one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from lanechange.cli import main, parse_args


def test_environment_sets_an_option(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LANECHANGE_BENCH_QUICK", "true")
    assert parse_args(["bench"]).quick is True


def test_command_line_beats_environment_beats_file(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    config = tmp_path / "lanechange.toml"
    config.write_text('[bench]\nonly = ["sim_bench"]\njson = "from-file.json"\n')
    assert parse_args(["--config", str(config), "bench"]).json == Path("from-file.json")
    assert parse_args(["--config", str(config), "bench"]).only == ["sim_bench"]
    monkeypatch.setenv("LANECHANGE_BENCH_JSON", "from-env.json")
    assert parse_args(["--config", str(config), "bench"]).json == Path("from-env.json")
    args = parse_args(["--config", str(config), "bench", "--json", "cli.json"])
    assert args.json == Path("cli.json")


def test_config_file_from_environment_variable(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[bench]\nquick = true\n")
    monkeypatch.setenv("LANECHANGE_CONFIG", str(config))
    assert parse_args(["bench"]).quick is True


def test_invalid_environment_value_is_one_line_naming_the_option(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("LANECHANGE_BENCH_ONLY", "no_such_bench")
    assert main(["bench"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--only" in err and "LANECHANGE_BENCH_ONLY" in err and "no_such_bench" in err


def test_invalid_flag_value_names_the_option(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("LANECHANGE_BENCH_QUICK", "perhaps")
    assert main(["bench"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--quick" in err


def test_unknown_key_in_config_file_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[bench]\nspeed = 3\n")
    assert main(["--config", str(config), "bench"]) == 2
    err = capsys.readouterr().err
    assert "'speed'" in err and "lanechange bench --help" in err


def test_broken_config_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[bench\n")
    assert main(["--config", str(config), "bench"]) == 2
    assert "not valid TOML" in capsys.readouterr().err
