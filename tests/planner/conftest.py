"""Planner test fixtures: Tracks for the generated map and (when present) the real one."""

from __future__ import annotations

from pathlib import Path

import pytest

from planner.track import Track

GENERATED_MAP = (
    Path(__file__).resolve().parents[2] / "mock_sim" / "data" / "generated_highway_map.csv"
)


@pytest.fixture(scope="session")
def generated_track() -> Track:
    return Track.from_csv(GENERATED_MAP)


@pytest.fixture(scope="session")
def real_track(real_map_path: Path) -> Track:
    return Track.from_csv(real_map_path)
