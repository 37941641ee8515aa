"""Control values through the memo against the reference, wire.parse_control_floats.

parse_control_value must give each value's reference answer bit for bit; ControlParser must
give, over any sequence of controls (values seen before, new ones, -0.0 next to 0.0, ints,
NaN, infinities, values beyond float32), the reference's answers, or None exactly when the
reference's values are not all finite; World.apply_control must store the same path as the
reference arithmetic would.
"""

from __future__ import annotations

import math
import struct
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import wire
from mock_sim.control_parse import ControlParser, parse_values
from mock_sim.wire_fast import _PARSE_DECADES_L, parse_control_value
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


def _scalar(value: float) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return parse_control_value(value)


@settings(max_examples=500, deadline=None)
@given(control_number)
def test_parse_control_value_equals_the_reference(value: float) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        expected = float(wire.parse_control_floats([value])[0])
    assert struct.pack("<d", _scalar(value)) == struct.pack("<d", expected), value


def test_parse_control_value_near_every_decade() -> None:
    """Float32 neighbours of every power of ten in the scalar branch's range, where the
    decade of a value could be taken one off."""
    values = list(EDGES)
    for e in range(-7, 8):
        p = np.float32(10.0**e)
        for direction in (np.float32(0.0), np.float32(1e30)):
            q = p
            for _ in range(6):
                values.append(float(q))
                q = np.nextafter(q, direction)
    values += [-v for v in values]
    for value in values:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # beyond float32: inf
            expected = float(wire.parse_control_floats([value])[0])
        if math.isfinite(expected):
            assert struct.pack("<d", _scalar(value)) == struct.pack("<d", expected), value


def test_the_scalar_branch_premises() -> None:
    """What parse_control_value's docstring relies on, checked on this platform: the negative
    decade thresholds are not float32 values (a float32 compares with them as with the exact
    powers), numpy's 10 ** k is exact for k = 1..12, and numpy's floor(log10) of every power
    of ten in range is its exponent or one less (either gives the power itself)."""
    for threshold in _PARSE_DECADES_L[:6]:
        assert float(np.float32(threshold)) != threshold
    assert (10.0 ** np.arange(1.0, 13.0) == np.array([float(10**k) for k in range(1, 13)])).all()
    for e in range(0, 6):
        assert np.floor(np.log10(np.float64(np.float32(10.0**e)))) in (e, e - 1)


@settings(max_examples=200, deadline=None)
@given(
    first=st.lists(control_number, max_size=40),
    steps=st.lists(
        st.tuples(st.integers(0, 45), st.integers(0, 45), st.lists(control_number, max_size=12)),
        min_size=1,
        max_size=6,
    ),
)
def test_control_parser_equals_the_reference_over_sequences(
    first: list[float], steps: list[tuple[int, int, list[float]]]
) -> None:
    """Each control re-sends a run of the previous one (from any offset, any length: the
    parser reuses it) and appends new values; or is anything else (a run that does not
    match)."""
    parser = ControlParser()
    values = first
    for skip, keep, fresh in steps:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            got = parser.parse_axis(values)
        assert _bits(got) == _bits(_reference(values)), values
        values = values[skip : skip + keep] + fresh


def test_parse_values_forms_agree() -> None:
    """Few new values go one by one, many in one numpy call: the same answers."""
    rng = np.random.default_rng(3)
    values = rng.uniform(-3000.0, 3000.0, 40).tolist() + [1e-6, 999999.9, 123.45675]
    many = parse_values(values)
    few = [parse_values([v])[0] for v in values]
    assert _bits(many) == _bits(few) == _bits(_reference(values))


def test_zero_and_negative_zero_keep_their_signs() -> None:
    parser = ControlParser()
    for values in ([0.0, 5.0], [-0.0, 5.0], [5.0, -0.0, 0.0], [-0.0, 5.0], [0, -0.0], [5.0]):
        assert _bits(parser.parse_axis(values)) == _bits(_reference(values)), values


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
