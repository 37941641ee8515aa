"""A sweep's grid: the TOML file, its cells, and the leaderboard (pure; no Ray, no torch).

File layout (examples/sweep-tiny.toml is a working one):

    [sweep]                 # shared by every cell
    seeds = [0, 1]          # training run seeds; every config is trained once per seed
    episodes = 20           # training laps per cell
    eval_episodes = 10      # evaluation laps per cell, on held-out seeds (agent/seeds.py)
    eval_seed = 0           # evaluation run seed
    eval_policy = "rule-based-dqn"
    eval_ticks_per_cycle = 3
    traffic = "udacity"
    map = "path/to/highway_map.csv"   # optional; default: the generated track

    [base]                  # training settings every cell shares ("dqn.*", "env.*")
    "env.max_steps" = 50

    [grid]                  # every combination of these lists is one config
    "dqn.learning_rate" = [2.5e-4, 5e-4]
    "env.safety_check" = [true, false]

Keys are `dqn.<field>` (agent.dqn.DQNConfig) and `env.<field>` (agent.env.EnvConfig; not the
map, which [sweep] sets for all). A cell is one config and one seed; its id hashes everything
its result depends on, so a finished cell is recognised on a rerun and changed settings are not.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agent.stats import mean_ci95, wilson_ci95

SECTIONS = ("dqn", "env")
SWEEP_DEFAULTS: dict[str, Any] = {
    "seeds": [0],
    "episodes": 20,
    "eval_episodes": 10,
    "eval_seed": 0,
    "eval_policy": "rule-based-dqn",
    "eval_ticks_per_cycle": 3,
    "traffic": "udacity",
    "map": None,
}
EVAL_POLICIES = ("dqn", "rule-based-dqn")
MAX_CELLS = 1000


class SweepError(ValueError):
    """A sweep file that cannot run as written (one line for the CLI)."""


def _field_defaults() -> dict[str, dict[str, Any]]:
    from agent.dqn import DQNConfig
    from agent.env import EnvConfig

    out: dict[str, dict[str, Any]] = {}
    for section, cls in (("dqn", DQNConfig), ("env", EnvConfig)):
        instance = cls()
        out[section] = {
            f.name: getattr(instance, f.name)
            for f in dataclasses.fields(cls)
            if isinstance(getattr(instance, f.name), bool | int | float | str)
            or (section == "env" and f.name == "max_steps")
        }
    return out


def check_value(key: str, value: Any, defaults: Mapping[str, Mapping[str, Any]]) -> Any:
    """A grid or base value, checked against the field's default type."""
    section, _, name = key.partition(".")
    if section not in SECTIONS or name not in defaults.get(section, {}):
        fields = ", ".join(f"{s}.{n}" for s in SECTIONS for n in defaults.get(s, {}))
        raise SweepError(f"unknown setting {key!r}; choose from {fields}")
    default = defaults[section][name]
    if default is None:  # env.max_steps: an int or absent
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
    elif isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    else:
        ok = isinstance(value, str)
    if not ok:
        raise SweepError(f"{key} = {value!r} does not fit (default {default!r})")
    return value


@dataclass(frozen=True)
class Cell:
    """One training run of the grid, then its evaluation."""

    config: tuple[tuple[str, Any], ...]  # sorted (key, value) of base + this grid point
    seed: int
    shared: tuple[tuple[str, Any], ...]  # the [sweep] settings (less seeds)
    varied: tuple[str, ...] = ()  # the [grid] keys, for the label (not part of the id)

    @property
    def config_id(self) -> str:
        text = json.dumps([self.config, self.shared], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:10]

    @property
    def id(self) -> str:
        return f"{self.config_id}-s{self.seed}"

    @property
    def label(self) -> str:
        shown = [(k, v) for k, v in self.config if k in self.varied]
        return ", ".join(f"{k}={v}" for k, v in shown) or "base settings"

    def setting(self, name: str) -> Any:
        return dict(self.shared)[name]


@dataclass(frozen=True)
class SweepSpec:
    cells: tuple[Cell, ...]
    shared: dict[str, Any]
    grid_keys: tuple[str, ...]


def load_spec(path: Path) -> SweepSpec:
    """Read and check a sweep file; every problem is one `SweepError` line."""
    try:
        document = tomllib.loads(path.read_text())
    except OSError as error:
        raise SweepError(f"cannot read {path}: {error.strerror or error}") from None
    except tomllib.TOMLDecodeError as error:
        raise SweepError(f"{path} is not valid TOML: {error}") from None
    return parse_spec(document, base_dir=path.parent)


def parse_spec(document: Mapping[str, Any], base_dir: Path = Path(".")) -> SweepSpec:
    unknown = sorted(set(document) - {"sweep", "base", "grid"})
    if unknown:
        raise SweepError(f"unknown table [{unknown[0]}]; a sweep has [sweep], [base] and [grid]")
    shared = dict(SWEEP_DEFAULTS)
    for key, value in document.get("sweep", {}).items():
        if key not in SWEEP_DEFAULTS:
            raise SweepError(f"unknown [sweep] setting {key!r}; choose from {', '.join(shared)}")
        shared[key] = value
    seeds = shared["seeds"]
    if not isinstance(seeds, list) or not seeds or not all(_is_int(s) for s in seeds):
        raise SweepError("[sweep] seeds must be a non-empty list of whole numbers")
    if len(set(seeds)) != len(seeds) or not all(0 <= s < 1000 for s in seeds):
        raise SweepError("[sweep] seeds must be distinct, each 0..999")
    for key in ("episodes", "eval_episodes"):
        if not _is_int(shared[key]) or not 1 <= shared[key] <= 1000:
            raise SweepError(f"[sweep] {key} must be a whole number 1..1000")
    if not _is_int(shared["eval_seed"]) or not 0 <= shared["eval_seed"] < 1000:
        raise SweepError("[sweep] eval_seed must be a whole number 0..999")
    if not _is_int(shared["eval_ticks_per_cycle"]) or shared["eval_ticks_per_cycle"] < 1:
        raise SweepError("[sweep] eval_ticks_per_cycle must be at least 1")
    if shared["eval_policy"] not in EVAL_POLICIES:
        raise SweepError(f"[sweep] eval_policy must be one of {', '.join(EVAL_POLICIES)}")
    if shared["map"] is not None:
        map_path = Path(shared["map"])
        map_path = map_path if map_path.is_absolute() else base_dir / map_path
        if not map_path.is_file():
            raise SweepError(f"[sweep] map {map_path} not found")
        shared["map"] = str(map_path)
    defaults = _field_defaults()
    base = {k: check_value(k, v, defaults) for k, v in document.get("base", {}).items()}
    grid: dict[str, list[Any]] = {}
    for key, values in document.get("grid", {}).items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"[grid] {key} must be a non-empty list of values")
        grid[key] = [check_value(key, v, defaults) for v in values]
    points = [dict(zip(grid, combo, strict=True)) for combo in itertools.product(*grid.values())]
    if len(points) * len(seeds) > MAX_CELLS:
        raise SweepError(f"{len(points) * len(seeds)} cells; a sweep runs at most {MAX_CELLS}")
    shared_items = tuple(sorted((k, v) for k, v in shared.items() if k != "seeds"))
    cells = tuple(
        Cell(tuple(sorted({**base, **point}.items())), int(seed), shared_items, tuple(grid))
        for point in points
        for seed in seeds
    )
    return SweepSpec(cells, shared, tuple(grid))


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def leaderboard(results: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per config over its seeds, best first: safety rate (laps without a collision,
    pooled over seeds), then mean speed. Failed cells count in `failed`, not in the figures."""
    by_config: dict[str, list[Mapping[str, Any]]] = {}
    for result in results:
        by_config.setdefault(result["config_id"], []).append(result)
    rows = []
    for config_id, cells in by_config.items():
        done = [c for c in cells if "eval" in c]
        row: dict[str, Any] = {
            "config_id": config_id,
            "label": cells[0]["label"],
            "config": cells[0]["config"],
            "seeds": sorted(c["seed"] for c in done),
            "failed": len(cells) - len(done),
        }
        if done:
            speeds = [float(c["eval"]["avg_speed_mph"]) for c in done]
            changes = [float(c["eval"]["avg_lane_changes"]) for c in done]
            laps = sum(int(c["eval"]["episodes"]) for c in done)
            safe = sum(round(c["eval"]["safety_rate"] * c["eval"]["episodes"]) for c in done)
            speed, speed_ci = mean_ci95(speeds)
            change, change_ci = mean_ci95(changes)
            safety, safety_ci = wilson_ci95(safe, laps)
            row.update(
                eval_laps=laps,
                avg_speed_mph=round(speed, 3),
                avg_speed_mph_ci95=[round(v, 3) for v in speed_ci],
                avg_lane_changes=round(change, 3),
                avg_lane_changes_ci95=[round(v, 3) for v in change_ci],
                safety_rate=round(safety, 4),
                safety_rate_ci95=[round(v, 4) for v in safety_ci],
                incidents_total=sum(int(c["eval"]["incidents_total"]) for c in done),
                train_wall_s=round(sum(float(c["train"]["wall_s"]) for c in done), 1),
            )
        rows.append(row)
    rows.sort(key=lambda r: (-r.get("safety_rate", -1.0), -r.get("avg_speed_mph", -math.inf)))
    for rank, row in enumerate(rows, start=1):
        row["rank"] = rank
    return rows


def _half(ci: Sequence[float]) -> float:
    return (ci[1] - ci[0]) / 2


def markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The leaderboard as a Markdown table (mean ± half-width of the 95% interval)."""
    lines = [
        "| rank | config | seeds | avg speed (MPH) | lane changes / lap | safety rate | "
        "incidents | failed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        if "avg_speed_mph" in row:
            low, high = row["safety_rate_ci95"]
            figures = [
                f"{row['avg_speed_mph']:.2f} ± {_half(row['avg_speed_mph_ci95']):.2f}",
                f"{row['avg_lane_changes']:.2f} ± {_half(row['avg_lane_changes_ci95']):.2f}",
                f"{row['safety_rate']:.2f} [{low:.2f}, {high:.2f}]",
                str(row["incidents_total"]),
            ]
        else:
            figures = ["-", "-", "-", "-"]
        seeds = ",".join(map(str, row["seeds"])) or "-"
        cells = [str(row["rank"]), f"`{row['label']}`", seeds, *figures, str(row["failed"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
