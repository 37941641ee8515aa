"""scripts/sweep_safety.py: its lap specs, and `--telemetry direct` driving the same lap as
the wire's reference path."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "sweep_safety.py"


def _sweep() -> ModuleType:
    spec = importlib.util.spec_from_file_location("sweep_safety", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_specs_cycle_map_traffic_and_ticks(tmp_path: Path) -> None:
    sweep = _sweep()
    real = tmp_path / "highway_map.csv"
    cells = [sweep.lap_spec("random", i, real, 100) for i in range(8)]
    assert [c["map"] is not None for c in cells] == [True, False] * 4
    assert [c["traffic"] for c in cells] == ["udacity"] * 2 + ["dense"] * 2 + ["udacity"] * 2 + [
        "dense"
    ] * 2
    assert [c["ticks"] for c in cells] == [1] * 4 + [3] * 4
    assert [c["seed"] for c in cells] == list(range(100, 108))


def test_direct_telemetry_drives_the_same_lap_as_the_wire() -> None:
    sweep = _sweep()
    # A generated-track lap, 3 ticks a frame, policy random (it changes lanes: the check works).
    spec = sweep.lap_spec("random", 5, None, 14_999_000)
    wire = sweep.run_one({**spec, "telemetry": "wire"})
    direct = sweep.run_one({**spec, "telemetry": "direct"})
    for lap in (wire, direct):
        lap.pop("wall_s")
        lap.pop("telemetry")
    assert wire["completed_lap"] and wire["lane_changes"] > 0
    assert direct == wire
