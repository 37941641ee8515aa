"""`lanechange train` options: presets, levers, and their values from the environment."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lanechange.cli import main, parse_args


def test_lever_flags_default_to_the_presets_and_read_bools_from_the_env(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    args = parse_args(["train"])
    assert args.preset == "default" and args.double is None and args.episodes is None
    assert parse_args(["train", "--no-double", "--n-step", "2"]).double is False
    monkeypatch.setenv("LANECHANGE_TRAIN_DOUBLE", "false")
    assert parse_args(["train"]).double is False
    monkeypatch.setenv("LANECHANGE_TRAIN_DUELING", "true")
    assert parse_args(["train"]).dueling is True


def test_an_unknown_preset_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["train", "--preset", "nope", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "unknown preset 'nope'" in err


@pytest.mark.parametrize("gamma", ["1", "0", "1.5", "nan"])
def test_a_gamma_outside_zero_one_is_one_line(
    gamma: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["train", "--gamma", gamma, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--gamma must lie in (0, 1)" in err
    assert not (tmp_path / "run").exists()  # refused before anything is written


@pytest.mark.parametrize(
    ("traffic", "message"),
    [
        ("udacity,nope", "unknown traffic 'nope'"),
        ("udacity,", "unknown traffic ''"),
    ],
)
def test_a_bad_traffic_curriculum_is_one_line(
    traffic: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["train", "--traffic", traffic, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_a_curriculum_is_single_process(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    code = main(["train", "--traffic", "udacity,dense", "--actors", "2", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "drop --actors" in err


def test_the_learner_flag_trains_and_is_recorded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert parse_args(["train"]).learner == "auto"
    out = tmp_path / "run"
    argv = ["train", "--preset", "paper", "--episodes", "1", "--max-steps", "6", "--no-progress"]
    code = main([*argv, "--learner", "inline", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    assert "train: 1 episodes" in capsys.readouterr().out
    manifest = json.loads((out / "model.json").read_text())
    assert manifest["info"]["args"]["learner"] == "inline"


def test_the_learner_flag_is_refused_with_actors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["train", "--learner", "inline", "--actors", "2", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "drop it with --actors" in err
