"""95% intervals for the Table II figures."""

from __future__ import annotations

import pytest

from agent.stats import mean_ci95, wilson_ci95


def test_mean_interval_matches_the_t_table() -> None:
    mean, (low, high) = mean_ci95([1.0, 2.0, 3.0, 4.0])
    # s = 1.2910, t(0.975, 3) = 3.1824, half = 3.1824 * 1.2910 / 2 = 2.0542
    assert mean == 2.5
    assert (low, high) == pytest.approx((2.5 - 2.0542, 2.5 + 2.0542), abs=1e-3)
    assert mean_ci95([7.0]) == (7.0, (7.0, 7.0))
    assert mean_ci95([3.0, 3.0, 3.0]) == (3.0, (3.0, 3.0))


def test_wilson_interval() -> None:
    p, (low, high) = wilson_ci95(20, 20)
    assert p == 1.0 and high == 1.0 and low == pytest.approx(0.8389, abs=1e-3)
    p, (low, high) = wilson_ci95(0, 10)
    assert p == 0.0 and low == 0.0 and high == pytest.approx(0.2775, abs=1e-3)
    with pytest.raises(ValueError):
        wilson_ci95(0, 0)
