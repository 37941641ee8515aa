"""`lanechange evaluate --ray`: the same figures and files as the local run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from lanechange.cli import main


def without_wall_times(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: without_wall_times(v) for k, v in value.items() if k != "wall_s"}
    if isinstance(value, list):
        return [without_wall_times(v) for v in value]
    return value


def test_four_lap_evaluation_on_ray_equals_the_local_run(
    ray_local: Any, tmp_path: Path, capsys: Any
) -> None:
    # 2 policies x 2 laps, coarse frames (K = 10) to keep the test to seconds per lap.
    common = ["evaluate", "--policies", "rule-based,random", "--episodes", "2"]
    common += ["--ticks-per-cycle", "10", "--seed", "3"]
    assert main([*common, "--json", str(tmp_path / "local.json")]) == 0
    local_out = capsys.readouterr()
    assert main([*common, "--json", str(tmp_path / "ray.json"), "--ray"]) == 0
    ray_out = capsys.readouterr()
    local = json.loads((tmp_path / "local.json").read_text())
    on_ray = json.loads((tmp_path / "ray.json").read_text())
    assert sum(len(p["laps"]) for p in on_ray["policies"].values()) == 4
    assert without_wall_times(on_ray) == without_wall_times(local)
    assert (tmp_path / "ray.md").read_text() == (tmp_path / "local.md").read_text()
    assert (tmp_path / "ray.png").stat().st_size > 0
    # The same per-lap progress lines, in the same order.
    progress = [line for line in local_out.err.splitlines() if line.startswith("evaluate: ")]
    assert progress == [x for x in ray_out.err.splitlines() if x.startswith("evaluate: ")]
    assert len(progress) == 4


def test_a_real_map_evaluation_on_ray_equals_the_local_run(
    ray_local: Any, real_map_path: Path, tmp_path: Path, capsys: Any
) -> None:
    """Round seven: on the real map a worker's laps named the worker's copy of the map, and the
    track's fit depended on the BLAS thread count (a worker runs one thread); both now match
    the local run."""
    common = ["evaluate", "--policies", "rule-based", "--episodes", "2", "--seed", "3"]
    common += ["--ticks-per-cycle", "10", "--map", str(real_map_path)]
    assert main([*common, "--json", str(tmp_path / "local.json")]) == 0
    assert main([*common, "--json", str(tmp_path / "ray.json"), "--ray"]) == 0
    capsys.readouterr()
    local = json.loads((tmp_path / "local.json").read_text())
    on_ray = json.loads((tmp_path / "ray.json").read_text())
    assert [lap["map"] for lap in on_ray["policies"]["rule-based"]["laps"]] == [
        str(real_map_path)
    ] * 2
    assert without_wall_times(on_ray) == without_wall_times(local)
