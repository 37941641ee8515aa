"""planner.trusted: the trusted constructor equals validation, field by field and bit for bit."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError

from planner.messages import Telemetry, validation_reason
from planner.trusted import trusted_telemetry


def _num(low: float, high: float) -> st.SearchStrategy[Any]:
    return st.one_of(
        st.floats(low, high),
        st.integers(math.ceil(low), math.floor(high)),
        st.just(-0.0),
    )


XY = _num(-1e5, 1e5)
row = st.tuples(
    st.integers(0, 1_000_000),
    XY,
    XY,
    _num(-200.0, 200.0),
    _num(-200.0, 200.0),
    _num(-1000.0, 1e5),
    _num(-1000.0, 1000.0),
).map(list)


@st.composite
def frames(draw: st.DrawFn) -> dict[str, Any]:
    n = draw(st.integers(0, 60))
    rows = draw(st.lists(row, max_size=20, unique_by=lambda r: r[0]))
    if draw(st.booleans()):  # ids as the JSON floats 3.0, not ints
        rows = [[float(r[0]), *r[1:]] for r in rows]
    return {
        "x": draw(XY),
        "y": draw(XY),
        "yaw": draw(_num(-360.0, 720.0)),
        "speed": draw(_num(0.0, 250.0)),
        "s": draw(_num(-1000.0, 1e5)),
        "d": draw(_num(-20.0, 32.0)),
        "previous_path_x": draw(st.lists(XY, min_size=n, max_size=n)),
        "previous_path_y": draw(st.lists(XY, min_size=n, max_size=n)),
        "end_path_s": draw(_num(-1000.0, 1e5)),
        "end_path_d": draw(_num(-100.0, 100.0)),
        "sensor_fusion": rows,
    }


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
    assert a == b and hash(a) == hash(b)
    assert a.model_fields_set == b.model_fields_set
    assert a.model_extra == b.model_extra
    assert a.model_dump() == b.model_dump()


@given(frames())
def test_trusted_equals_validation_for_any_valid_frame(obj: dict[str, Any]) -> None:
    assert_identical(trusted_telemetry(obj), Telemetry.model_validate(obj))


@pytest.mark.parametrize(
    ("key", "bad"),
    [("x", "NaN"), ("speed", "INFINITY"), ("yaw", math.nan), ("d", math.inf)],
)
def test_non_finite_numbers_get_validations_error(key: str, bad: Any) -> None:
    obj = {
        "x": 1.0,
        "y": 2.0,
        "yaw": 0.0,
        "speed": 10.0,
        "s": 5.0,
        "d": 6.0,
        "previous_path_x": [1.0],
        "previous_path_y": [2.0],
        "end_path_s": 0.0,
        "end_path_d": 0.0,
        "sensor_fusion": [[0, 1.0, 2.0, 0.0, 0.0, 3.0, 6.0]],
    }
    obj[key] = bad
    with pytest.raises(ValidationError) as trusted_error:
        trusted_telemetry(obj)
    with pytest.raises(ValidationError) as wire_error:
        Telemetry.model_validate(obj)
    assert validation_reason(trusted_error.value) == validation_reason(wire_error.value)


def test_a_nan_in_a_path_or_a_row_is_rejected_too() -> None:
    obj: dict[str, Any] = {
        "x": 1.0, "y": 2.0, "yaw": 0.0, "speed": 10.0, "s": 5.0, "d": 6.0,
        "previous_path_x": [1.0, "NaN"], "previous_path_y": [2.0, 3.0],
        "end_path_s": 0.0, "end_path_d": 0.0, "sensor_fusion": [],
    }  # fmt: skip
    with pytest.raises(ValidationError):
        trusted_telemetry(obj)
    obj["previous_path_x"] = [1.0, 2.0]
    obj["sensor_fusion"] = [[0, 1.0, math.nan, 0.0, 0.0, 3.0, 6.0]]
    with pytest.raises(ValidationError):
        trusted_telemetry(obj)
    with pytest.raises(ValidationError):
        trusted_telemetry({"x": 1.0})
