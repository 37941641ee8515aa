"""planner.trusted_telemetry: the compiled check accepts exactly the frames pydantic accepts,
and the object it builds is pydantic's, field for field and bit for bit.

Frames are arbitrary numbers in the producer's layout, each number drawn near its field's
bounds (on them, one float inside or outside), anywhere inside, or NaN and infinities; the
reference is `Telemetry.model_validate` of the same frame as the wire's JSON object (ids as
ints, rows and paths as lists).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from planner.messages import MAX_PATH_POINTS, MAX_SENSOR_ROWS, Telemetry
from planner.trusted_telemetry import _LIMITS, CAR_COLUMNS, SCALARS, telemetry_from_columns
from tests.telemetry_identity import assert_same_telemetry

SCALAR_KEYS = ("x", "y", "yaw", "speed", "s", "d", "end_path_s", "end_path_d")


def _valid_number(limits: tuple[float, float]) -> st.SearchStrategy[float]:
    low, high = limits
    edges = [low, high, math.nextafter(low, math.inf), math.nextafter(high, -math.inf), 0.0, -0.0]
    return st.one_of(st.floats(low, high), st.sampled_from(edges))


def _any_number(limits: tuple[float, float]) -> st.SearchStrategy[float]:
    return st.one_of(
        _valid_number(limits),
        st.sampled_from(_just_outside(limits)),
        st.floats(allow_nan=False, allow_infinity=False),
    )


def _just_outside(limits: tuple[float, float]) -> list[float]:
    low, high = limits
    return [
        math.nextafter(low, -math.inf),
        math.nextafter(high, math.inf),
        math.nan,
        math.inf,
        -math.inf,
    ]


def _limits_of_each(n_cars: int, n_path: int) -> list[tuple[float, float]]:
    """The (low, high) of every number of a frame, in the layout's order."""
    rows = [(float(a), float(b)) for a, b in _LIMITS.tolist()]
    out = rows[:SCALARS]
    for c in range(CAR_COLUMNS):
        out += [rows[SCALARS + c]] * n_cars
    return out + [rows[SCALARS + CAR_COLUMNS]] * (2 * n_path)


@st.composite
def frames(
    draw: st.DrawFn, valid: bool = True, max_cars: int = 14, max_path: int = 60
) -> tuple[list[float], int, int]:
    """A frame's numbers: each within its field's bounds (`valid`), or anything."""
    n_cars = draw(st.integers(0, max_cars))
    n_path = draw(st.integers(0, max_path))
    number = _valid_number if valid else _any_number
    values = [draw(number(limits)) for limits in _limits_of_each(n_cars, n_path)]
    return values, n_cars, n_path


def _wire_object(values: list[float], n_cars: int, n_path: int) -> dict[str, Any]:
    """The same frame as the JSON object a socket delivers."""
    obj: dict[str, Any] = dict(zip(SCALAR_KEYS, values[:SCALARS], strict=True))
    cols = [values[SCALARS + c * n_cars : SCALARS + (c + 1) * n_cars] for c in range(6)]
    obj["sensor_fusion"] = [[i, *(col[i] for col in cols)] for i in range(n_cars)]
    path_at = SCALARS + CAR_COLUMNS * n_cars
    obj["previous_path_x"] = values[path_at : path_at + n_path]
    obj["previous_path_y"] = values[path_at + n_path :]
    return obj


def _outcomes(values: list[float], n_cars: int, n_path: int) -> tuple[Any, Any]:
    fast = telemetry_from_columns(np.array(values, dtype=np.float64), values, n_cars, n_path)
    try:
        reference: Any = Telemetry.model_validate(_wire_object(values, n_cars, n_path))
    except ValidationError:
        reference = None
    return fast, reference


@settings(max_examples=300, deadline=None)
@given(frame=frames())
def test_a_valid_frame_is_built_as_pydantic_builds_it(frame: tuple[list[float], int, int]) -> None:
    values, n_cars, n_path = frame
    fast, reference = _outcomes(values, n_cars, n_path)
    assert reference is not None and fast is not None
    assert_same_telemetry(fast, reference)


@settings(max_examples=300, deadline=None)
@given(frame=frames(), slot=st.integers(0, 10_000), pick=st.integers(0, 4))
def test_one_number_just_outside_its_bounds_is_refused_as_pydantic_refuses_it(
    frame: tuple[list[float], int, int], slot: int, pick: int
) -> None:
    values, n_cars, n_path = frame
    values = list(values)
    at = slot % len(values)
    values[at] = _just_outside(_limits_of_each(n_cars, n_path)[at])[pick]
    fast, reference = _outcomes(values, n_cars, n_path)
    assert fast is None and reference is None


@settings(max_examples=200, deadline=None)
@given(frame=frames(valid=False, max_cars=4, max_path=4))
def test_any_frame_gets_pydantic_s_verdict(frame: tuple[list[float], int, int]) -> None:
    values, n_cars, n_path = frame
    fast, reference = _outcomes(values, n_cars, n_path)
    assert (fast is None) == (reference is None)
    if fast is not None:
        assert_same_telemetry(fast, reference)


def test_a_frame_off_the_track_is_left_to_pydantic() -> None:
    # The ego 25 m off the centre line (d beyond EGO_D_RANGE_M): pydantic's `implausible:d`.
    values = [900.0, 1100.0, 0.0, 20.0, 120.0, 40.0, 150.0, 6.0]
    assert telemetry_from_columns(np.array(values), values, 0, 0) is None
    with pytest.raises(ValidationError):
        Telemetry.model_validate(_wire_object(values, 0, 0))


def test_the_lengths_are_checked() -> None:
    values = [900.0, 1100.0, 0.0, 20.0, 120.0, 6.0, 150.0, 6.0, 1.0]  # one number too many
    assert telemetry_from_columns(np.array(values), values, 0, 0) is None
    assert telemetry_from_columns(np.array(values[:8]), values, 0, 0) is None  # list differs
    too_long = [900.0] * (SCALARS + 2 * (MAX_PATH_POINTS + 1))
    assert telemetry_from_columns(np.array(too_long), too_long, 0, MAX_PATH_POINTS + 1) is None
    too_many = [5.0] * (SCALARS + CAR_COLUMNS * (MAX_SENSOR_ROWS + 1))
    assert telemetry_from_columns(np.array(too_many), too_many, MAX_SENSOR_ROWS + 1, 0) is None


def test_an_empty_frame_and_a_full_one() -> None:
    for n_cars, n_path in ((0, 0), (MAX_SENSOR_ROWS, MAX_PATH_POINTS)):
        values = [900.0, 1100.0, 359.9, 49.5, 120.0, 6.0, 150.0, 6.0]
        values += [10.0] * (CAR_COLUMNS * n_cars) + [1234.5] * (2 * n_path)
        fast, reference = _outcomes(values, n_cars, n_path)
        assert fast is not None and reference is not None
        assert_same_telemetry(fast, reference)
