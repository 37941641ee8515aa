"""`lanechange sweep`: train and evaluate every cell of a grid as Ray tasks; a leaderboard.

Each cell (agent/distributed/sweep_spec.py) is one Ray task: `agent.train.train` in a temp
folder on the worker, then `agent.evaluate.evaluate` of the trained model on held-out
evaluation seeds. The task returns its figures, the model and the metrics, and the driver
writes them under OUT/cells/<cell id>/ as each one finishes, so workers need no shared disk and
an interrupted sweep keeps every finished cell: a rerun skips cells whose result.json exists
(a cell cut off mid-training starts again). At the end: OUT/leaderboard.{md,json,png}.
"""

from __future__ import annotations

import json
import logging
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from agent.distributed.cluster import ShippedFile, connect, materialise, quiet_worker, ship
from agent.distributed.sweep_spec import Cell, SweepSpec, leaderboard, markdown

log = logging.getLogger(__name__)

CELLS = "cells"
RESULT = "result.json"
ERROR = "error.json"


def train_args_for(cell: Cell, out: Path, map_path: Path | None) -> Any:
    """The `agent.train.TrainArgs` of a cell (its base + grid settings over the defaults)."""
    from agent.dqn import DQNConfig
    from agent.env import EnvConfig
    from agent.train import TrainArgs

    sections: dict[str, dict[str, Any]] = {"dqn": {}, "env": {}}
    for key, value in cell.config:
        section, _, name = key.partition(".")
        sections[section][name] = value
    env = replace(EnvConfig(map_path=map_path, traffic=cell.setting("traffic")), **sections["env"])
    return TrainArgs(
        episodes=cell.setting("episodes"),
        seed=cell.seed,
        out=out,
        learner="inline",  # one Ray task, one CPU: no second process beside it
        env=env,
        dqn=replace(DQNConfig(), **sections["dqn"]),
    )


def run_cell(cell: Cell, map_file: ShippedFile | None) -> dict[str, Any]:
    """Train and evaluate one cell (a Ray task; also callable in-process)."""
    from agent.evaluate import evaluate, make_lap_runner
    from agent.train import train

    quiet_worker()
    map_path = materialise(map_file)
    with tempfile.TemporaryDirectory(prefix="lanechange-cell-") as folder:
        result = train(train_args_for(cell, Path(folder) / "train", map_path), progress=False)
        policy = cell.setting("eval_policy")
        runner = make_lap_runner(
            map_path,
            cell.setting("traffic"),
            cell.setting("eval_ticks_per_cycle"),
            result.model_path,
        )
        table = evaluate([policy], cell.setting("eval_episodes"), cell.setting("eval_seed"), runner)
        rows = result.rows
        return {
            **describe(cell),
            "train": {
                "episodes": result.episodes_done,
                "wall_s": round(result.wall_s, 2),
                "last_avg_speed_mph": rows[-1]["avg_speed_mph"],
                "last_lane_changes": rows[-1]["lane_changes"],
            },
            "eval": table["policies"][policy],
            "eval_seeds": table["seeds"],
            "files": {
                "model.safetensors": result.model_path.read_bytes(),
                "model.json": result.model_path.with_suffix(".json").read_bytes(),
                "metrics.csv": (result.model_path.parent / "metrics.csv").read_bytes(),
            },
        }


def describe(cell: Cell) -> dict[str, Any]:
    return {
        "cell": cell.id,
        "config_id": cell.config_id,
        "label": cell.label,
        "config": dict(cell.config),
        "seed": cell.seed,
        "shared": dict(cell.shared),
    }


def finished(out: Path, cell: Cell) -> dict[str, Any] | None:
    """The saved result of a finished cell, or None."""
    path = out / CELLS / cell.id / RESULT
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _save(out: Path, result: Mapping[str, Any]) -> None:
    from agent.checkpoint import atomic_write_bytes, atomic_write_json

    folder = out / CELLS / str(result["cell"])
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in result.get("files", {}).items():
        atomic_write_bytes(folder / name, data)
    record = {k: v for k, v in result.items() if k != "files"}
    (folder / ERROR).unlink(missing_ok=True)
    atomic_write_json(folder / RESULT, record)  # last: its presence means the cell is done


def _save_error(out: Path, cell: Cell, message: str) -> dict[str, Any]:
    from agent.checkpoint import atomic_write_json

    folder = out / CELLS / cell.id
    folder.mkdir(parents=True, exist_ok=True)
    record = {**describe(cell), "error": message}
    atomic_write_json(folder / ERROR, record)
    return record


def run_sweep(
    spec: SweepSpec,
    out: Path,
    address: str | None = None,
    progress: bool = True,
    on_cell: Callable[[str, Mapping[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run the cells not finished yet; write the leaderboard. Returns {"ran", "skipped",
    "failed", "leaderboard", "files"}."""
    results: dict[str, dict[str, Any]] = {}
    todo: list[Cell] = []
    for cell in spec.cells:
        done = finished(out, cell)
        if done is not None:
            results[cell.id] = done
        else:
            todo.append(cell)
    skipped = len(results)
    failed: list[str] = []
    if todo:
        ray = connect(address)
        task = ray.remote(num_cpus=1, max_retries=1)(run_cell)
        map_file = ship(Path(spec.shared["map"])) if spec.shared["map"] else None
        map_ref = ray.put(map_file)
        pending = {task.remote(cell, map_ref): cell for cell in todo}
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(spec.cells), initial=skipped, unit="cell", dynamic_ncols=True)
        try:
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                cell = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except (ray.exceptions.RayTaskError, ray.exceptions.RayActorError) as error:
                    cause = getattr(error, "cause", None) or error
                    message = str(cause).splitlines()[0] if str(cause) else repr(cause)
                    log.warning("cell %s failed: %s", cell.id, message)
                    results[cell.id] = _save_error(out, cell, message)
                    failed.append(cell.id)
                    continue
                _save(out, result)
                results[cell.id] = {k: v for k, v in result.items() if k != "files"}
                if bar is not None:
                    bar.set_postfix(cell=cell.id, mph=result["eval"]["avg_speed_mph"])
                    bar.update(1)
                if on_cell is not None:
                    on_cell(cell.id, results[cell.id])
        finally:
            if bar is not None:
                bar.close()
            for ref in pending:
                ray.cancel(ref)
    board = leaderboard([results[c.id] for c in spec.cells if c.id in results])
    files = write_leaderboard(out, board, spec)
    return {
        "ran": len(todo) - len(failed),
        "skipped": skipped,
        "failed": failed,
        "leaderboard": board,
        "files": files,
    }


def write_leaderboard(out: Path, board: Sequence[Mapping[str, Any]], spec: SweepSpec) -> list[Path]:
    from agent.checkpoint import atomic_write_bytes, atomic_write_json

    table = markdown(board)
    md, js, png = out / "leaderboard.md", out / "leaderboard.json", out / "leaderboard.png"
    atomic_write_bytes(md, (table + "\n").encode())
    atomic_write_json(
        js,
        {"settings": spec.shared, "grid": list(spec.grid_keys), "leaderboard": list(board)},
    )
    plot_leaderboard(board, png)
    return [md, js, png]


def plot_leaderboard(board: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Mean evaluation speed per config with its 95% interval, safety rate written on each."""
    from agent.mplconfig import ensure_config_dir

    ensure_config_dir()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in board if "avg_speed_mph" in r]
    fig, axis = plt.subplots(figsize=(8, 1.2 + 0.5 * max(len(rows), 1)))
    labels = [f"#{r['rank']} {r['label']}"[:60] for r in rows]
    speeds = [float(r["avg_speed_mph"]) for r in rows]
    low = [s - float(r["avg_speed_mph_ci95"][0]) for s, r in zip(speeds, rows, strict=True)]
    high = [float(r["avg_speed_mph_ci95"][1]) - s for s, r in zip(speeds, rows, strict=True)]
    positions = list(range(len(rows)))[::-1]
    axis.barh(positions, speeds, xerr=[low, high], capsize=3, color="tab:gray")
    for y, row, speed in zip(positions, rows, speeds, strict=True):
        axis.text(speed, y, f"  safety {row['safety_rate']:.2f}", va="center", fontsize=8)
    axis.set_yticks(positions, labels, fontsize=8)
    axis.set_xlabel("evaluation average speed (MPH)")
    if speeds:
        axis.set_xlim(min(speeds) - 5, 52)
    axis.set_title("Sweep leaderboard (best first)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
