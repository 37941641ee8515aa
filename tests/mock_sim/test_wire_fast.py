"""The lean and the scalar wire numbers against the reference, wire.wire_numbers."""

from __future__ import annotations

import struct
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import wire
from mock_sim.wire_fast import wire_number, wire_numbers_f32, wire_pair_kernel
from tests.mock_sim.test_telemetry_direct import EDGES, numbers


def _bits(value: float | str) -> bytes | str:
    return value if isinstance(value, str) else struct.pack("<d", value)


def _reference(values: list[float]) -> list[float | str]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # float32 overflow, as on the wire
        return wire.wire_numbers(values)


@settings(max_examples=300, deadline=None)
@given(st.lists(numbers, max_size=40))
def test_lean_array_form_equals_the_reference(values: list[float]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        v32 = np.array(values, dtype=np.float64).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the lean form raises no floating-point warning
        got = wire_numbers_f32(v32)
    assert [_bits(g) for g in got] == [_bits(r) for r in _reference(values)]


@settings(max_examples=500, deadline=None)
@given(numbers)
def test_scalar_form_equals_the_reference(value: float) -> None:
    assert _bits(wire_number(value)) == _bits(_reference([value])[0]), value


@settings(max_examples=500, deadline=None)
@given(numbers, numbers)
def test_pair_kernel_equals_the_reference_where_it_says_exact(x: float, y: float) -> None:
    """`wire_pair_kernel` (World.path_head): where it says exact, both numbers are the
    reference's bit for bit; it says so for every pair of map-scale numbers, and never for
    NaN or infinities (World.path_head then asks `wire_number`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        wire_x, wire_y, exact = wire_pair_kernel(x, y)
        x32, y32 = float(np.float32(x)), float(np.float32(y))
    if exact:
        assert (_bits(wire_x), _bits(wire_y)) == tuple(_bits(r) for r in _reference([x, y]))
    if all(1e-3 < abs(v) < 1e5 for v in (x32, y32)):
        assert exact
    if not all(np.isfinite([x32, y32])):
        assert not exact


def test_both_forms_on_the_edges_and_float32_neighbours_of_powers_of_ten() -> None:
    values = list(EDGES)
    for e in range(-8, 9):
        p = np.float32(10.0**e)
        for direction in (np.float32(0.0), np.float32(1e30)):
            q = p
            for _ in range(4):
                q = np.nextafter(q, direction)
                values.append(float(q))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        v32 = np.array(values, dtype=np.float64).astype(np.float32)
    expected = [_bits(r) for r in _reference(values)]
    assert [_bits(g) for g in wire_numbers_f32(v32)] == expected
    assert [_bits(wire_number(v)) for v in values] == expected
