"""Shared fixtures. The real Udacity map is read from ../shared and never committed."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
REAL_MAP_PATH = REPO_ROOT.parent / "shared" / "udacity" / "highway_map.csv"


@pytest.fixture(scope="session")
def real_map_path() -> Path:
    """Path of the real track's highway_map.csv; skips the test when it is not beside the repo."""
    if not REAL_MAP_PATH.is_file():
        pytest.skip(
            f"real map not found at {REAL_MAP_PATH} (it lives in ../shared, never in the repo)"
        )
    return REAL_MAP_PATH
