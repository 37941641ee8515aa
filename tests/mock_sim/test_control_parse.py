"""apply_control's lean control parse against the reference, wire.parse_control_floats."""

from __future__ import annotations

import math
import struct
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import wire
from mock_sim.control_parse import parse_control_pair
from tests.mock_sim.test_telemetry_direct import EDGES, numbers

control_number = st.one_of(
    numbers,
    st.floats(100.0, 3000.0),  # map coordinates, the usual case
    st.integers(-(10**6), 10**6),
    st.sampled_from([0, -0.0, 0.0, 1e-6, 999999.9, 1e6, 1e39]),
)


def _reference(values: list[float]) -> list[float] | None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # float32 overflow: inf, rejected
        parsed = wire.parse_control_floats(values).astype(np.float64)
        return parsed.tolist() if math.isfinite(parsed.sum()) else None


def _bits(values: list[float] | None) -> list[bytes] | None:
    return None if values is None else [struct.pack("<d", v) for v in values]


def _lean(values: list[float]) -> list[float] | None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        got = parse_control_pair(values)
    return None if got is None else got.tolist()


@settings(max_examples=400, deadline=None)
@given(
    st.one_of(st.lists(control_number, max_size=60), st.lists(st.floats(1e-3, 9e5), max_size=60))
)
def test_lean_parse_equals_the_reference(values: list[float]) -> None:
    assert _bits(_lean(values)) == _bits(_reference(values)), values


def test_lean_parse_near_every_decade() -> None:
    """Float32 neighbours of every power of ten, alone and among map coordinates."""
    values = [v for v in EDGES if math.isfinite(v)]
    for e in range(-7, 8):
        p = np.float32(10.0**e)
        for direction in (np.float32(0.0), np.float32(1e30)):
            q = p
            for _ in range(6):
                values.append(float(q))
                q = np.nextafter(q, direction)
    values += [-v for v in values]
    for value in values:
        for group in ([value], [value, 1234.5678, 98.765432]):
            assert _bits(_lean(group)) == _bits(_reference(group)), group


def test_apply_control_stores_the_reference_path() -> None:
    """A lap's controls through World.apply_control against the reference arithmetic."""
    from mock_sim.api import MockSim
    from mock_sim.driver import LaneKeeper

    sim = MockSim(None, "udacity", 0)
    driver = LaneKeeper(sim.track)
    world = sim.world
    for consumed in range(0, 400, 7):
        x, y = driver.points(consumed)
        if consumed % 21 == 0:
            x = [v + 0.5 for v in x]  # a path that does not continue the last one
        sim.apply_control(x, y)
        n = len(x)
        both = wire.parse_control_floats([*x, *y]).astype(np.float64)
        dist = np.hypot(both[:n] - world.x, both[n:] - world.y)
        best = int(dist.argmin())
        start = best + 1 if best != 0 or dist[0] == 0.0 else 0
        assert _bits(world.path_x) == _bits(both[start:n].tolist())
        assert _bits(world.path_y) == _bits(both[n + start :].tolist())
        sim.advance(7)
