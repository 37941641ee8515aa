"""Control values as the simulator stores them: `wire.parse_control_floats` without the
Python-level wrappers around its numpy calls, for `World.apply_control`.

The same operations in the same order as the reference, so the same bits
(tests/mock_sim/test_control_parse.py): np.round with no decimals is np.rint, ndarray.min and
max are minimum.reduce and maximum.reduce, and in the usual branch (every magnitude in
(0, 1e6)) every result is finite by construction, so the reference's finiteness test is left
out there.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from mock_sim import wire

_min = np.minimum.reduce
_max = np.maximum.reduce


def parse_control_pair(values: list[float]) -> np.ndarray | None:
    """parse_control_floats(values) as float64, or None if any value is not finite (then the
    simulator rejects the control)."""
    v = np.array(values, dtype=np.float32).astype(np.float64)
    if v.size:
        a = np.abs(v)
        if _min(a) > 0.0 and _max(a) < 1e6:
            scale = 10.0 ** (6.0 - np.floor(np.log10(a)))
            out = np.rint(v * scale)
            out /= scale
            return out.astype(np.float32).astype(np.float64)
    both = wire.parse_control_floats(values).astype(np.float64)
    # A float64 sum of float32 values cannot overflow, so it is finite iff every value is.
    return both if math.isfinite(both.sum()) else None


def parse_and_trim(
    values: list[float], n: int, x: float, y: float
) -> tuple[np.ndarray, int] | None:
    """parse_control_pair(values) (n x values, then n y values, float64), with the index of
    the first point World.apply_control keeps for a car at (x, y): after the closest point
    (the first of equal distances), or 0 when that is point 0 at a distance above 0 (a path
    starting ahead of the car). None if any value is not finite.

    The usual branch (every magnitude in (0, 1e6)): the logarithms and powers in numpy, as
    the reference takes them, the rest (rint, division, the float32 casts, the distances and
    their argmin) by `_round_and_trim`, the same operations in the same order."""
    v = np.array(values, dtype=np.float32).astype(np.float64)
    a, usual = _abs_in_range(v)
    if usual:
        scale = 10.0 ** (6.0 - np.floor(np.log10(a)))
        return _round_and_trim(v, scale, n, x, y)
    both = parse_control_pair(values)
    if both is None:
        return None
    dist = np.hypot(both[:n] - x, both[n:] - y)
    best = int(dist.argmin())  # first index wins on ties
    start = best + 1 if best != 0 or dist[0] == 0.0 else 0
    return both, start


@numba.njit(cache=True)
def _abs_in_range(v: np.ndarray) -> tuple[np.ndarray, bool]:
    """(|v|, whether every magnitude is in (0, 1e6): min > 0 and max < 1e6, NaN failing)."""
    a = np.abs(v)
    usual = a.size > 0
    for i in range(a.size):
        if not (a[i] > 0.0 and a[i] < 1e6):
            usual = False
    return a, usual


@numba.njit(cache=True)
def _round_and_trim(
    v: np.ndarray, scale: np.ndarray, n: int, x: float, y: float
) -> tuple[np.ndarray, int]:
    """parse_control_pair's usual branch after its scale (rint(v s) / s, through float32),
    then World.apply_control's closest point: np.hypot (the C library's, in numba and numpy
    alike) and argmin (the first NaN, else the first smallest)."""
    out = np.empty(v.size)
    for i in range(v.size):
        out[i] = np.float64(np.float32(np.rint(v[i] * scale[i]) / scale[i]))
    best = 0
    best_d = math.inf
    d0 = 0.0
    for i in range(n):
        d = np.hypot(out[i] - x, out[n + i] - y)
        if i == 0:
            d0 = d
        if best_d != best_d:  # a NaN found: argmin's answer
            continue
        if d != d or i == 0 or d < best_d:
            best, best_d = i, d
    start = best + 1 if best != 0 or d0 == 0.0 else 0
    return out, start
