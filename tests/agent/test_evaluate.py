"""Table II summary, Markdown and the policy registry entries for the DQN."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.evaluate import evaluate, markdown_table, summarise
from agent.seeds import EVAL_OFFSET, eval_seed, train_seed
from lanechange.errors import CliError
from lanechange.policies import POLICIES, make_policy
from planner.actions import Action
from tests.agent.helpers import car, scene


def lap(speed: float, changes: int, collisions: int = 0, vetoes: int = 0, aborts: int = 0) -> dict:
    incidents = {"max_accel": 0, "max_jerk": 0, "speed_limit": 0, "out_of_lane": 0}
    return {
        "avg_speed_mph": speed,
        "lane_changes": changes,
        "collisions": collisions,
        "completed_lap": True,
        "vetoes": vetoes,
        "aborts": aborts,
        "incidents": {**incidents, "collision": collisions},
    }


def test_summary_of_laps() -> None:
    row = summarise([lap(46.0, 8), lap(48.0, 10, collisions=1, vetoes=4), lap(47.0, 9)])
    assert row["episodes"] == 3
    assert row["avg_speed_mph"] == pytest.approx(47.0)
    assert row["avg_speed_mph_ci95"][0] < 47.0 < row["avg_speed_mph_ci95"][1]
    assert row["avg_lane_changes"] == pytest.approx(9.0)
    assert row["safety_rate"] == pytest.approx(2 / 3, abs=1e-4)
    assert row["incidents"]["collision"] == 1 and row["incidents_total"] == 1
    assert row["avg_vetoes"] == pytest.approx(4 / 3, abs=1e-3)


def test_evaluate_uses_eval_seeds_for_every_policy() -> None:
    seen: list[tuple[str, int]] = []

    def runner(name: str, sim_seed: int) -> dict:
        seen.append((name, sim_seed))
        return lap(45.0 + sim_seed % 3, 5)

    result = evaluate(["a", "b"], 3, 2, runner)
    seeds = [eval_seed(2, i) for i in range(3)]
    assert result["seeds"] == seeds
    assert seen == [("a", s) for s in seeds] + [("b", s) for s in seeds]
    assert all(s >= EVAL_OFFSET for s in seeds)
    # Training seeds never reach the evaluation range.
    assert train_seed(999, 999) < EVAL_OFFSET
    table = markdown_table(result["policies"])
    assert table.count("\n") == 3 and "| a |" in table


def test_dqn_policies_are_registered(tmp_path: Path) -> None:
    assert not POLICIES["dqn"].safety_check
    assert POLICIES["rule-based-dqn"].safety_check
    policy = make_policy("rule-based-dqn")  # the shipped model
    assert policy.act(scene(cars=(car(1, 1, 12.0, 25.0),))) in tuple(Action)
    with pytest.raises(CliError, match="not found"):
        make_policy("dqn", tmp_path / "missing.safetensors")


def test_table_shows_aborts_and_the_check_cost() -> None:
    policies = {
        "dqn": summarise([lap(47.0, 9), lap(48.0, 9)]),
        "rule-based-dqn": summarise([lap(46.0, 8, aborts=1), lap(46.5, 8, vetoes=2, aborts=3)]),
    }
    assert policies["rule-based-dqn"]["avg_aborts"] == pytest.approx(2.0)
    table = markdown_table(policies)
    assert "aborts / lap" in table and "check cost (MPH)" in table
    row = next(line for line in table.splitlines() if line.startswith("| rule-based-dqn |"))
    assert "| 2.00 ± " in row  # aborts per lap
    assert "| 1.25 |" in row  # 47.5 - 46.25 MPH: the speed the check costs
