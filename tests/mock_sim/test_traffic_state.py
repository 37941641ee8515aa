"""Small helpers of the traffic state (mock_sim.traffic_state) against the numpy calls they
replace."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import traffic, traffic_lanes, traffic_safety, traffic_spawn, traffic_state
from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper
from mock_sim.traffic_state import append1


@settings(max_examples=100, deadline=None)
@given(values=st.lists(st.floats(allow_nan=True), max_size=12), last=st.floats(allow_nan=True))
def test_append1_equals_np_append_for_floats(values: list[float], last: float) -> None:
    arr = np.array(values, dtype=np.float64)
    fast, ref = append1(arr, last), np.append(arr, last)
    assert fast.dtype == ref.dtype
    assert fast.tobytes() == ref.tobytes()


@given(values=st.lists(st.booleans(), max_size=12), last=st.booleans())
def test_append1_equals_np_append_for_bools(values: list[bool], last: bool) -> None:
    arr = np.array(values, dtype=bool)
    fast, ref = append1(arr, last), np.append(arr, last)
    assert fast.dtype == ref.dtype
    assert np.array_equal(fast, ref)


def test_append1_falls_back_for_other_dtypes() -> None:
    ints = np.arange(3)
    assert np.append(ints, 0.5).tolist() == append1(ints, 0.5).tolist()


@settings(max_examples=200, deadline=None)
@given(
    xs=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=40),
    ys=st.lists(st.floats(-1e3, 1e3), min_size=40, max_size=40),
)
def test_hypot_on_two_floats_equals_hypot_on_arrays(xs: list[float], ys: list[float]) -> None:
    # TrafficState._cross_few relies on it (one car's chord length against the vector form).
    ax, ay = np.array(xs), np.array(ys[: len(xs)])
    ref = np.hypot(ax, ay)
    for i in range(ax.size):
        assert float(np.hypot(xs[i], ys[i])) == ref[i]


def _state_digest(monkeypatch: pytest.MonkeyPatch, vector_only: bool, profile: str) -> str:
    if vector_only:  # every fast path off: the numpy forms throughout
        monkeypatch.setattr(traffic_state, "FEW_CROSSINGS", 0)
        monkeypatch.setattr(traffic, "SMALL_BRAKE_PAIRS", -1)
        monkeypatch.setattr(traffic, "FLOAT_SEARCH_CARS", 0)
        monkeypatch.setattr(traffic_safety, "SMALL_SLOT_BODIES", -1)
        monkeypatch.setattr(traffic_lanes, "FLOAT_LANE_CARS", 0)
        monkeypatch.setattr(traffic_spawn, "FLOAT_SPAWN_CARS", 0)
        monkeypatch.setattr(
            traffic_state.TrafficState,
            "_refresh_chord_one",
            lambda self, i: self._refresh_chords(np.array([i])),
        )
    sim = MockSim(None, profile, 3, start="scattered")
    keeper = LaneKeeper(sim.track, laps=0.05)
    tr = sim.world.traffic
    digest = hashlib.sha256()
    consumed = 0
    while sim.ticks < 400:
        x, y = keeper.points(consumed)
        sim.apply_control(x, y)
        for _ in range(10):
            sim.advance(1)
            state = np.stack([tr.x, tr.y, tr.v, tr.lat, tr.safe_accel, tr.desired_mph])
            digest.update(state.tobytes())
        consumed += 10
    monkeypatch.undo()
    return digest.hexdigest()


@pytest.mark.parametrize("profile", ["udacity", "dense"])
def test_fast_paths_equal_the_numpy_forms(monkeypatch: pytest.MonkeyPatch, profile: str) -> None:
    fast = _state_digest(monkeypatch, False, profile)
    assert fast == _state_digest(monkeypatch, True, profile)
