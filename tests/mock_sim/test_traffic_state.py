"""Small helpers of the traffic state (mock_sim.traffic_state) against the numpy calls they
replace."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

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
