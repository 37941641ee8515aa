"""Table II statistics: means with 95% intervals over laps.

Means of per-lap figures use the Student t interval (n - 1 degrees of freedom; a single lap
gives a zero-width interval). The safety rate is a proportion, so it uses the Wilson score
interval, which stays inside [0, 1] and is honest at 20/20 (about [0.84, 1.0]).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from scipy import stats

Z95 = 1.959963984540054


def mean_ci95(values: Sequence[float]) -> tuple[float, tuple[float, float]]:
    n = len(values)
    if n == 0:
        raise ValueError("no values")
    mean = math.fsum(values) / n
    if n == 1:
        return mean, (mean, mean)
    var = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    half = float(stats.t.ppf(0.975, n - 1)) * math.sqrt(var / n)
    return mean, (mean - half, mean + half)


def wilson_ci95(successes: int, n: int) -> tuple[float, tuple[float, float]]:
    if n <= 0:
        raise ValueError("no trials")
    p = successes / n
    denom = 1.0 + Z95**2 / n
    centre = (p + Z95**2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / denom
    return p, (max(0.0, centre - half), min(1.0, centre + half))
