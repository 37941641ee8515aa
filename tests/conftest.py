"""Shared fixtures. The real Udacity map is read from ../shared and never committed."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the property tests on a fixed, derandomised set of examples so that a green build is
# reproducible; locally they explore new examples on every run (and keep failures in .hypothesis).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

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
