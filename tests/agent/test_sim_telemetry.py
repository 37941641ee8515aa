"""agent.sim_telemetry: the in-process frame equals the wire path (print, parse, validate)."""

from __future__ import annotations

import struct
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from agent.sim_telemetry import sim_telemetry, wire_telemetry
from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper
from planner.messages import Telemetry

_SIMS: dict[str, MockSim] = {}


def _bits(value: Any) -> Any:
    """A value with every float replaced by (type, its bits), recursively."""
    if isinstance(value, tuple):
        return ("tuple", tuple(_bits(v) for v in value))
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    return (type(value).__name__, value)


def assert_identical(a: Telemetry, b: Telemetry) -> None:
    assert list(a.__dict__) == list(b.__dict__)
    for name in a.__dict__:
        assert _bits(a.__dict__[name]) == _bits(b.__dict__[name]), name
    assert a == b and a.model_fields_set == b.model_fields_set


@settings(max_examples=25, deadline=None)
@given(
    traffic=st.sampled_from(["udacity", "dense"]),
    seed=st.integers(0, 2**31 - 1),
    ticks=st.integers(0, 300),
    k=st.sampled_from([1, 3, 10]),
)
def test_in_process_frames_equal_the_wire_path(traffic: str, seed: int, ticks: int, k: int) -> None:
    sim = _SIMS.setdefault(traffic, MockSim(None, traffic, 0))
    sim.reset(seed)
    driver = LaneKeeper(sim.track)
    consumed = 0
    while True:
        assert_identical(sim_telemetry(sim), wire_telemetry(sim))
        if sim.ticks >= ticks:
            break
        sim.apply_control(*driver.points(consumed))
        sim.advance(k)
        consumed += k


def test_on_the_real_map(real_map_path) -> None:
    sim = MockSim(real_map_path, "udacity", 3)
    sim.reset(3)
    driver = LaneKeeper(sim.track)
    for consumed in range(0, 600, 3):
        assert_identical(sim_telemetry(sim), wire_telemetry(sim))
        sim.apply_control(*driver.points(consumed))
        sim.advance(3)
