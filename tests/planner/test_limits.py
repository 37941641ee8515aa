"""The planner's copy of the simulator's monitors, on hand-computed paths (PROTOCOL.md §7)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.limits import MAX_STEP_M, monitor, sim_round, step_lengths_m


def _straight(accel_mps2: float, seconds: float, v0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0, int(seconds / 0.02) + 1) * 0.02
    x = v0 * t + 0.5 * accel_mps2 * t * t
    return x, np.zeros_like(x)


def test_accelerating_at_12_flags_and_at_8_does_not() -> None:
    assert not monitor(*_straight(12.0, 2.0)).accel_ok
    report = monitor(*_straight(8.0, 2.0))
    assert report.accel_ok
    assert report.max_accel_mps2 == pytest.approx(8.0, abs=0.05)


def test_circle_normal_acceleration() -> None:
    radius, v = 50.0, 20.0  # a_N = v^2 / r = 8
    theta = np.arange(0, 400) * v * 0.02 / radius
    x, y = radius * np.cos(theta), radius * np.sin(theta)
    report = monitor(x, y, from_rest=False)
    assert max(report.accel) == pytest.approx(8.0, rel=0.01)


def test_jerk_from_a_step_in_acceleration() -> None:
    # 1 s at constant speed, then 3 s at 6 m/s^2: the 1 s mean |a| jumps by 6.
    t1 = np.arange(0, 51) * 0.02
    x1 = 10.0 * t1
    t2 = np.arange(1, 151) * 0.02
    x2 = x1[-1] + 10.0 * t2 + 3.0 * t2 * t2
    x = np.concatenate([x1, x2])
    report = monitor(x, np.zeros_like(x), from_rest=False)
    assert report.max_jerk_mps3 == pytest.approx(6.0, abs=0.6)
    assert report.jerk_ok


def test_speed_limit_is_per_step() -> None:
    x = np.array([0.0, 0.44, 0.88, 0.88 + MAX_STEP_M + 1e-4])
    assert not monitor(x, np.zeros_like(x)).speed_ok
    assert monitor(x[:3], np.zeros(3)).speed_ok


def test_sim_round_keeps_7_significant_digits() -> None:
    values = sim_round([1234.56789, 909.48001, 0.0, -277.67291])
    assert values.tolist() == pytest.approx([1234.568, 909.48, 0.0, -277.6729], abs=1e-4)
    assert step_lengths_m([0.0, 3.0], [0.0, 4.0]).tolist() == [5.0]
