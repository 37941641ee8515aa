"""Control values as the simulator stores them: `wire.parse_control_floats` without the
Python-level wrappers around its numpy calls, for `World.apply_control`.

The same operations in the same order as the reference, so the same bits
(tests/mock_sim/test_control_parse.py): np.round with no decimals is np.rint, ndarray.min and
max are minimum.reduce and maximum.reduce, and in the usual branch (every magnitude in
(0, 1e6)) every result is finite by construction, so the reference's finiteness test is left
out there.

`parse_and_trim` (what apply_control calls) does that usual branch and the trim in one
compiled pass, `parse_trim_kernel`, without numpy's logarithms and powers: a float32 magnitude's
decade floor(log10 a) is found from exact float32 thresholds, and the scale 10 ** (6 - decade)
is the one numpy's own expression gave at the threshold (`decade_tables`). Numpy's answer is
the same for every float32 of a decade (checked for all of them, 1 232 348 159 values, and at
every array position near the thresholds, by scripts/prove_control_decades.py; a check at
import keeps numpy's logarithms on a machine where the thresholds would disagree).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numba
import numpy as np
from numba.extending import register_jitable

from mock_sim import wire

_min = np.minimum.reduce
_max = np.maximum.reduce

# The decades a float32 magnitude in (0, 1e6) can have: floor(log10(a)) = -45 (the smallest
# subnormal, 1.4e-45) to 5.
LOW_DECADE = -45
HIGH_DECADE = 5


def decade_tables() -> tuple[np.ndarray, bool]:
    """(tables, trusted): tables[0, j] is the smallest float32 at or above 10**(LOW_DECADE + j)
    (computed exactly, as a float64), so a float32 magnitude a in (0, 1e6) lies in decade
    LOW_DECADE + j for the largest j with a >= tables[0, j]; tables[1, j] is numpy's own
    `10.0 ** (6.0 - np.floor(np.log10(a)))` for a = tables[0, j], the reference's scale for
    that decade. trusted: numpy's floor(log10) gives exactly those decades at each threshold
    and at the float32 just below it (the only magnitudes where a log10 a few ulps off could
    change the floor); where it does not, `parse_and_trim` keeps numpy's logarithms.
    scripts/prove_control_decades.py checks every float32 in (0, 1e6) on this machine."""
    thresholds = []
    for k in range(LOW_DECADE, HIGH_DECADE + 1):
        exact = Fraction(10) ** k
        f = np.float32(float(exact))
        while Fraction(float(f)) < exact:
            f = np.nextafter(f, np.float32(np.inf))
        while f > 0 and Fraction(float(np.nextafter(f, np.float32(0.0)))) >= exact:
            f = np.nextafter(f, np.float32(0.0))
        thresholds.append(float(f))
    low = np.array(thresholds, dtype=np.float64)
    scale = 10.0 ** (6.0 - np.floor(np.log10(low)))
    below = np.nextafter(low[1:].astype(np.float32), np.float32(0.0)).astype(np.float64)
    decades = np.arange(LOW_DECADE, HIGH_DECADE + 1, dtype=np.float64)
    trusted = bool(
        (np.floor(np.log10(low)) == decades).all()
        and (np.floor(np.log10(below)) == decades[1:] - 1.0).all()
    )
    return np.stack((low, scale)), trusted


_TABLES, _TABLES_TRUSTED = decade_tables()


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

    The usual branch (every magnitude in (0, 1e6)) in one compiled pass, `parse_trim_kernel`:
    the reference's scale 10 ** (6 - floor(log10 |v|)) by a table lookup (`decade_tables`),
    the rest (rint, division, the float32 casts, the distances and their argmin) the same
    operations in the same order. Where numpy's logarithms are not trusted at the decade
    thresholds, the earlier form: the logarithms and powers in numpy, the rest by
    `_round_and_trim`."""
    if not _TABLES_TRUSTED:
        return parse_and_trim_with_logs(values, n, x, y)
    out, start, usual = parse_trim_kernel(np.array(values, dtype=np.float32), n, x, y, _TABLES)
    if usual:
        return out, start
    return _parse_and_trim_rest(values, n, x, y)


def parse_and_trim_with_logs(
    values: list[float], n: int, x: float, y: float
) -> tuple[np.ndarray, int] | None:
    """parse_and_trim with the usual branch's logarithms and powers in numpy, as the
    reference takes them, the rest by `_round_and_trim` (the form before the table; where
    numpy's logarithms are not trusted at the thresholds it is parse_and_trim's)."""
    v = np.array(values, dtype=np.float32).astype(np.float64)
    a, usual = _abs_in_range(v)
    if usual:
        scale = 10.0 ** (6.0 - np.floor(np.log10(a)))
        return _round_and_trim(v, scale, n, x, y)
    return _parse_and_trim_rest(values, n, x, y)


def _parse_and_trim_rest(
    values: list[float], n: int, x: float, y: float
) -> tuple[np.ndarray, int] | None:
    """parse_and_trim outside the usual branch (a magnitude of 0, of 1e6 or more, or not
    finite), by the reference's numpy steps."""
    both = parse_control_pair(values)
    if both is None:
        return None
    dist = np.hypot(both[:n] - x, both[n:] - y)
    best = int(dist.argmin())  # first index wins on ties
    start = best + 1 if best != 0 or dist[0] == 0.0 else 0
    return both, start


@register_jitable  # compiled into the kernels that call it
def _trim_start(out: np.ndarray, n: int, x: float, y: float) -> int:
    """World.apply_control's closest point over out[:n], out[n:]: np.hypot (the C library's,
    in numba and numpy alike) and argmin (the first NaN, else the first smallest)."""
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
    return best + 1 if best != 0 or d0 == 0.0 else 0


@numba.njit(cache=True)
def trim_start_at(values: np.ndarray, x_at: int, y_at: int, n: int, x: float, y: float) -> int:
    """`_trim_start` over parsed values (the n x values at x_at, the n y values at y_at): the
    index of the first of those points World.apply_control keeps for a car at (x, y)."""
    both = np.empty(2 * n)
    both[:n] = values[x_at : x_at + n]
    both[n:] = values[y_at : y_at + n]
    return _trim_start(both, n, x, y)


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
    start = _trim_start(out, n, x, y)
    return out, start


@numba.njit(cache=True)
def parse_trim_kernel(
    v32: np.ndarray, n: int, x: float, y: float, tables: np.ndarray
) -> tuple[np.ndarray, int, bool]:
    """parse_and_trim's usual branch from the float32 values: (values, start, True), or
    (unfilled, 0, False) when some magnitude is not in (0, 1e6) (NaN included). Per value the
    reference's steps: float64 of the float32, the scale of its decade (`decade_tables`:
    the last threshold at or below |v|, found from the top decade down), then
    `_round_and_trim`'s."""
    m = v32.size
    out = np.empty(m)
    if m == 0:
        return out, 0, False
    for i in range(m):
        a = abs(np.float64(v32[i]))
        if not (a > 0.0 and a < 1e6):
            return out, 0, False
    low = tables[0]
    scale = tables[1]
    top = low.size - 1
    for i in range(m):
        v = np.float64(v32[i])
        a = abs(v)
        j = top
        while a < low[j]:  # ends: a float32 magnitude > 0 is >= low[0], its smallest subnormal
            j -= 1
        s = scale[j]
        out[i] = np.float64(np.float32(np.rint(v * s) / s))
    return out, _trim_start(out, n, x, y), True
