"""Determinism fingerprint of the traffic model (issue 11 item 4).

Speed work on traffic `sense`/`plan` must leave the world byte-identical: these hashes of every
car's state (x, y, v, lane offset, active) over 600 ticks, for ten configurations, were
recorded from the straightforward model of issue 9 before it was optimised, and re-recorded
once since, when the braking rule changed on purpose (round 3: every body ahead in a car's
band, not only the nearest; one s-per-metre bound for the whole track; traffic cuts in ahead of
the ego only where the ego's controller could stop). A change here means the traffic behaves
differently: explain it, then re-record with
`python -m tests.mock_sim.test_traffic_fingerprint`.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper
from tests.conftest import REAL_MAP_PATH

TICKS = 600
# (profile, n_cars, start, seed, ego: "keep" drives lane 1 at 20 m/s, "stop" halts at tick 150)
CONFIGS: tuple[tuple[str, int | None, str, int, str], ...] = (
    ("udacity", None, "parked", 0, "keep"),
    ("udacity", None, "scattered", 1, "keep"),
    ("udacity", None, "scattered", 2, "stop"),
    ("dense", None, "parked", 3, "keep"),
    ("dense", None, "scattered", 4, "keep"),
    ("dense", None, "scattered", 5, "stop"),
    ("dense", 60, "scattered", 6, "stop"),
    ("udacity", 200, "scattered", 7, "keep"),
    ("dense", 200, "scattered", 8, "stop"),
    ("dense", 2, "scattered", 9, "keep"),
)

EXPECTED: dict[str, str] = {
    "udacity/None/parked/0/keep/real": "17d1a55028229b6a",
    "udacity/None/scattered/1/keep/real": "3db0f90d6bf7438b",
    "udacity/None/scattered/2/stop/real": "f70dab7dc1f21dff",
    "dense/None/parked/3/keep/real": "507b9207132b7895",
    "dense/None/scattered/4/keep/real": "e6c725e24784005f",
    "dense/None/scattered/5/stop/real": "19a6323a0b323a8e",
    "dense/60/scattered/6/stop/real": "0a65922dd0a772f5",
    "udacity/200/scattered/7/keep/real": "6fab3845b6284269",
    "dense/200/scattered/8/stop/real": "19c79fc182abff10",
    "dense/2/scattered/9/keep/real": "dfaa4f97f6f452f3",
}


def fingerprint(profile: str, n_cars: int | None, start: str, seed: int, ego: str) -> str:
    """sha256 of every car's state after each tick, on the real map when it is present."""
    map_path = REAL_MAP_PATH if REAL_MAP_PATH.is_file() else None
    sim = MockSim(map_path, profile, seed, n_cars=n_cars, start=start)
    keeper = LaneKeeper(sim.track, laps=0.1)
    tr = sim.world.traffic
    digest = hashlib.sha256()
    consumed = 0
    while sim.ticks < TICKS:
        if ego == "stop" and sim.ticks >= 150:
            sim.apply_control([], [])
        else:
            x, y = keeper.points(consumed)
            sim.apply_control(x, y)
        for _ in range(10):
            sim.advance(1)
            state = np.stack([tr.x, tr.y, tr.v, tr.lat, tr.active.astype(np.float64)])
            digest.update(np.ascontiguousarray(state, dtype=np.float64).tobytes())
        consumed += 10
    return digest.hexdigest()[:16]


def _key(config: tuple[str, int | None, str, int, str]) -> str:
    return "/".join(str(c) for c in config) + ("/real" if REAL_MAP_PATH.is_file() else "/gen")


@pytest.mark.parametrize("config", CONFIGS, ids=[_key(c) for c in CONFIGS])
def test_traffic_fingerprint_unchanged(config: tuple[str, int | None, str, int, str]) -> None:
    key = _key(config)
    if key not in EXPECTED:
        pytest.skip(f"no recorded fingerprint for {key}")
    assert fingerprint(*config) == EXPECTED[key]


if __name__ == "__main__":
    for c in CONFIGS:
        print(f'    "{_key(c)}": "{fingerprint(*c)}",')
