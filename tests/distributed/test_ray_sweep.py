"""`lanechange sweep`: a 2-cell grid on Ray, its leaderboard, and a rerun that skips both."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from lanechange.cli import main

SWEEP = """
[sweep]
seeds = [1]
episodes = 1
eval_episodes = 1
eval_ticks_per_cycle = 10

[base]
"env.max_steps" = 10
"dqn.learning_starts" = 8
"dqn.batch_size" = 8

[grid]
"dqn.gamma" = [0.9, 0.95]
"""


def test_two_cell_sweep_writes_its_leaderboard_and_a_rerun_skips_both(
    ray_local: Any, tmp_path: Path, capsys: Any
) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(SWEEP)
    out = tmp_path / "sweep"
    assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "ran 2, skipped 0" in printed
    board = json.loads((out / "leaderboard.json").read_text())["leaderboard"]
    assert [row["rank"] for row in board] == [1, 2]
    assert {row["config"]["dqn.gamma"] for row in board} == {0.9, 0.95}
    assert all(row["eval_laps"] == 1 and row["failed"] == 0 for row in board)
    assert "| 1 |" in (out / "leaderboard.md").read_text()
    assert (out / "leaderboard.png").stat().st_size > 0
    cells = sorted((out / "cells").iterdir())
    assert len(cells) == 2
    for cell in cells:
        result = json.loads((cell / "result.json").read_text())
        assert result["eval"]["episodes"] == 1
        assert all(seed >= 1_000_000 for seed in result["eval_seeds"])  # held-out seeds
        assert (cell / "model.safetensors").is_file() and (cell / "metrics.csv").is_file()
    stamps = {cell.name: (cell / "result.json").stat().st_mtime_ns for cell in cells}

    assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 0
    assert "ran 0, skipped 2" in capsys.readouterr().out
    assert {c.name: (c / "result.json").stat().st_mtime_ns for c in cells} == stamps
