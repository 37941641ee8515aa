"""The planner's compiled kernels (numba) give the bits of their own Python source.

Each kernel is an `@numba.njit` function; `kernel.py_func` is the same source run by the
interpreter. Equality is exact (bytes), over arbitrary inputs: the lap fingerprint
(scripts/lap_fingerprint.py) relies on it.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import PlannerConfig
from planner.speed import _profile_kernel, speed_profile

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
speed = st.floats(min_value=0.0, max_value=30.0, allow_nan=False)
leader = st.tuples(st.floats(min_value=-10.0, max_value=150.0), speed)


def _same(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> bool:
    return all(x.dtype == y.dtype and x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))


@settings(max_examples=300, deadline=None)
@given(
    v0=speed,
    a0=st.floats(min_value=-10.0, max_value=4.0),
    n=st.integers(min_value=0, max_value=120),
    leaders=st.lists(leader, max_size=4),
    v_cap=speed,
    curvature=st.one_of(st.just(0.0), st.floats(min_value=0.0, max_value=0.1)),
    close=st.booleans(),
    step_s=st.sampled_from([0.02, 0.1, 0.25]),
)
def test_speed_profile_kernel_matches_its_source(
    v0: float,
    a0: float,
    n: int,
    leaders: list[tuple[float, float]],
    v_cap: float,
    curvature: float,
    close: bool,
    step_s: float,
) -> None:
    config = PlannerConfig()
    gaps = np.array([g for g, _ in leaders], dtype=np.float64)
    speeds = np.array([v for _, v in leaders], dtype=np.float64)
    args = (v0, a0, n, gaps, speeds, v_cap, curvature, close, step_s, -3.0)
    constants = (
        config.speed_gain_per_s,
        config.max_accel_mps2,
        config.accel_budget_mps2**2,
        config.accel_noise_mps2,
        config.max_decel_mps2,
        config.comfort_decel_mps2,
        config.min_gap_m,
        config.time_gap_s,
        0.25,
        config.car_length_m,
        config.max_jerk_mps3 * step_s,
        config.emergency_jerk_mps3 * step_s,
    )
    compiled = _profile_kernel(*args, *constants)
    interpreted = _profile_kernel.py_func(*args, *constants)
    assert _same(compiled, interpreted)


def test_speed_profile_keeps_its_shapes_for_empty_and_negative_lengths() -> None:
    config = PlannerConfig()
    for n in (0, -2):
        v, a, d = speed_profile(10.0, 0.0, n, [], 20.0, config)
        assert v.shape == a.shape == d.shape == (0,)
        assert v.dtype == np.float64
    v, _, d = speed_profile(10.0, 0.0, 5, [(30.0, 8.0)], 20.0, config)
    assert v.shape == (5,) and np.all(np.diff(d) > 0.0)
