"""The Ray-free pieces of agent.distributed: sweep files, leaderboard, exploration spread,
shipping files to workers, a rollout worker in-process, and the error without Ray."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.distributed.actor import RolloutWorker, actor_epsilon, transitions
from agent.distributed.cluster import RayMissing, materialise, require_ray, ship
from agent.distributed.sweep_spec import SweepError, leaderboard, markdown, parse_spec
from agent.env import EnvConfig
from agent.state import GRID_SHAPE
from lanechange.cli import main


def test_actor_epsilons_spread_from_the_schedule_to_nearly_greedy() -> None:
    assert actor_epsilon(0.5, 0, 1) == 0.5
    spread = [actor_epsilon(0.5, i, 4) for i in range(4)]
    assert spread[0] == 0.5 and spread == sorted(spread, reverse=True)
    assert spread[-1] == pytest.approx(0.5**8)
    assert actor_epsilon(1.0, 3, 4) == 1.0  # all explore fully at the start, as single-process


def test_grid_times_seeds_gives_cells_with_stable_distinct_ids() -> None:
    document = {
        "sweep": {"seeds": [0, 1], "episodes": 3},
        "base": {"env.max_steps": 20},
        "grid": {"dqn.learning_rate": [1e-4, 2e-4], "env.safety_check": [True, False]},
    }
    spec = parse_spec(document)
    assert len(spec.cells) == 8
    assert len({c.id for c in spec.cells}) == 8
    assert len({c.config_id for c in spec.cells}) == 4
    again = parse_spec(document)
    assert [c.id for c in again.cells] == [c.id for c in spec.cells]
    changed = parse_spec({**document, "sweep": {"seeds": [0, 1], "episodes": 4}})
    assert not {c.id for c in changed.cells} & {c.id for c in spec.cells}
    assert "env.max_steps" not in spec.cells[0].label  # labels show what the grid varies


@pytest.mark.parametrize(
    ("document", "message"),
    [
        ({"grid": {"dqn.lr": [1]}}, "unknown setting 'dqn.lr'"),
        ({"grid": {"dqn.gamma": ["high"]}}, "does not fit"),
        ({"grid": {"dqn.gamma": []}}, "non-empty list"),
        ({"sweep": {"seeds": [1, 1]}}, "distinct"),
        ({"sweep": {"speed": 1}}, "unknown [sweep] setting"),
        ({"sweep": {"eval_policy": "random"}}, "eval_policy"),
        ({"tune": {}}, "unknown table [tune]"),
        ({"base": {"env.safety_check": 1}}, "does not fit"),
    ],
)
def test_bad_sweep_files_are_one_line_errors(document: dict, message: str) -> None:
    with pytest.raises(SweepError) as error:
        parse_spec(document)
    assert message in str(error.value) and "\n" not in str(error.value)


def cell(config_id: str, seed: int, speed: float, safe: float, laps: int = 4) -> dict[str, Any]:
    return {
        "config_id": config_id,
        "label": config_id,
        "config": {},
        "seed": seed,
        "train": {"wall_s": 1.0},
        "eval": {
            "episodes": laps,
            "avg_speed_mph": speed,
            "avg_lane_changes": 3.0,
            "safety_rate": safe,
            "incidents_total": 0,
        },
    }


def test_leaderboard_ranks_by_safety_then_speed_and_counts_failures() -> None:
    results = [
        cell("fast-unsafe", 0, 48.0, 0.5),
        cell("fast-unsafe", 1, 48.0, 0.75),
        cell("slow-safe", 0, 44.0, 1.0),
        cell("mid-safe", 0, 46.0, 1.0),
        {"config_id": "broken", "label": "broken", "config": {}, "seed": 0, "error": "x"},
    ]
    board = leaderboard(results)
    assert [r["config_id"] for r in board] == ["mid-safe", "slow-safe", "fast-unsafe", "broken"]
    unsafe = board[2]
    assert unsafe["eval_laps"] == 8 and unsafe["safety_rate"] == pytest.approx(5 / 8)
    assert board[3]["failed"] == 1 and "avg_speed_mph" not in board[3]
    table = markdown(board)
    assert table.count("\n") == 5 and "| 4 | `broken` | - |" in table


def test_shipped_files_arrive_with_their_companions(tmp_path: Path) -> None:
    model = tmp_path / "model.safetensors"
    model.write_bytes(b"weights")
    model.with_suffix(".json").write_text("{}")
    shipped = ship(model, (".json",))
    assert shipped is not None and ship(None) is None
    target = materialise(shipped)
    assert target is not None and target != model
    assert target.read_bytes() == b"weights"
    assert target.with_suffix(".json").read_text() == "{}"
    assert materialise(shipped) == target  # once per content


def test_rollout_worker_returns_chunks_and_the_lap_summary() -> None:
    from agent.network import QNetwork

    worker = RolloutWorker(EnvConfig(max_steps=7), None, index=0, seed=0)
    worker.set_weights(QNetwork().state_dict(), 3)
    first = worker.collect(lap_seed=11, max_steps=4, epsilon=0.0)
    assert len(first["action"]) == 4 and first["episode"] is None
    assert first["weights_version"] == 3 and first["grid"].shape == (4, *GRID_SHAPE)
    rest = worker.collect(lap_seed=11, max_steps=4, epsilon=1.0)
    assert len(rest["action"]) == 3 and rest["episode"] is not None  # the lap went on
    assert np.array_equal(rest["grid"][0], first["next_grid"][-1])
    rows = transitions(rest)
    assert len(rows) == 3 and rows[0][1] == int(rest["action"][0])


def test_without_ray_the_commands_name_the_install_command(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: Any
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(RayMissing, match=r"pip install 'lanechange\[ray\]'"):
        require_ray()
    out = tmp_path / "out"
    for argv in (
        ["evaluate", "--ray", "--episodes", "1", "--json", str(out / "t.json")],
        ["train", "--actors", "2", "--episodes", "1", "--out", str(out / "run")],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "pip install 'lanechange[ray]'" in err[0], err
    sweep = tmp_path / "s.toml"
    sweep.write_text("[sweep]\nseeds = [0]\n")
    assert main(["sweep", str(sweep), "--out", str(out / "sweep")]) == 2
    assert "pip install 'lanechange[ray]'" in capsys.readouterr().err


def test_ray_without_actors_is_refused(tmp_path: Path, capsys: Any) -> None:
    assert main(["train", "--ray", "--out", str(tmp_path / "run")]) == 2
    assert "--ray needs --actors" in capsys.readouterr().err


def test_ray_stays_at_the_edge() -> None:
    """DESIGN.md: only agent/distributed and the CLI import Ray, and only inside functions."""
    import ast
    import subprocess

    root = Path(__file__).resolve().parents[2]
    for package in ("bridge", "planner", "agent", "mock_sim", "lanechange"):
        for path in (root / package).rglob("*.py"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [alias.name.split(".")[0] for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    names = [node.module.split(".")[0]]
                if "ray" not in names:
                    continue
                relative = path.relative_to(root).as_posix()
                assert relative.startswith(("agent/distributed/", "lanechange/")), relative
                assert node.col_offset > 0, f"{relative}: import ray at module level"
    probe = (
        "import sys, lanechange.cli, agent.train, agent.evaluate, agent.distributed.apex, "
        "agent.distributed.sweep, agent.distributed.evaluate; "
        "lanechange.cli.build_parser(); print('ray' in sys.modules)"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120
    )
    assert done.stdout.strip() == "False", done.stderr
