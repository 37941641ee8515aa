"""The traffic cars' forward "raycast" (PROTOCOL.md §8): the nearest body ahead of each car.

Pure numpy. `nearest_hit` compares every car with every body; `nearest_hit_sorted` gives the
same answer, bit for bit, comparing only the pairs whose x coordinates are close (found by
sorting), which is the cheaper form for many cars (tests/mock_sim/test_raycast.py).
"""

from __future__ import annotations

from functools import cache

import numpy as np

SENSOR_AHEAD_M = 2.03
RAY_LENGTH_M = 50.0  # [UNCONF] the scene's ray length is not readable
HALF_LENGTH_M = 4.47 / 2.0
RAY_HALF_WIDTH_M = 2.43 / 2.0 + 0.3
# A hit lies within RAY_LENGTH_M ahead of the sensor and RAY_HALF_WIDTH_M to its side, so
# within about 50.03 m of it in x: pairs farther apart in x cannot hit (with a wide margin).
_X_WINDOW_M = RAY_LENGTH_M + 10.0


def nearest_hit(sensor: np.ndarray, u: np.ndarray, body: np.ndarray) -> tuple[np.ndarray, ...]:
    """For each car c (sensor (2, n) at its nose, unit heading u (2, n)), among the bodies
    (2, m), m >= n, the first n being the cars themselves: the body its ray hits nearest
    (index; 0 if none) and the distance from the ray's start past half a car length (inf if
    none). Ties go to the lowest body index."""
    n = sensor.shape[1]
    rel = body[:, None, :] - sensor[:, :, None]
    rx, ry = rel
    ux, uy = u[0][:, None], u[1][:, None]
    lon = rx * ux + ry * uy
    side = np.abs(rx * uy - ry * ux)
    hit = (side < RAY_HALF_WIDTH_M) & (lon > -HALF_LENGTH_M) & (lon < RAY_LENGTH_M)
    hit &= _off_diagonal(n, body.shape[1])
    dist = np.where(hit, np.maximum(lon - HALF_LENGTH_M, 0.0), np.inf)
    j = dist.argmin(axis=1)
    # The value at j (hits are finite, misses inf: no NaN); minimum.reduce is what .min calls.
    return j, np.minimum.reduce(dist, axis=1)


@cache
def _off_diagonal(n: int, m: int) -> np.ndarray:
    """(n, m) mask, False where a car would see itself (read-only: shared between calls)."""
    mask = ~np.eye(n, m, dtype=bool)
    mask.setflags(write=False)
    return mask


def nearest_hit_sorted(
    sensor: np.ndarray, u: np.ndarray, body: np.ndarray
) -> tuple[np.ndarray, ...]:
    """nearest_hit, bit for bit: the same per-pair arithmetic on the pairs within _X_WINDOW_M
    in x, the same ties (the lowest body index)."""
    n, m = sensor.shape[1], body.shape[1]
    order = np.argsort(body[0], kind="stable")
    xs = body[0][order]
    start = np.searchsorted(xs, sensor[0] - _X_WINDOW_M, side="left")
    stop = np.searchsorted(xs, sensor[0] + _X_WINDOW_M, side="right")
    counts = np.minimum(stop - start, m)
    total = int(counts.sum())
    lead = np.zeros(n, dtype=np.int64)
    best = np.full(n, np.inf)
    if total == 0:
        return lead, best
    rows = np.repeat(np.arange(n), counts)
    offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    cols = order[np.repeat(start, counts) + offsets]
    rx = body[0, cols] - sensor[0, rows]
    ry = body[1, cols] - sensor[1, rows]
    ux, uy = u[0, rows], u[1, rows]
    lon = rx * ux + ry * uy
    side = np.abs(rx * uy - ry * ux)
    hit = (side < RAY_HALF_WIDTH_M) & (lon > -HALF_LENGTH_M) & (lon < RAY_LENGTH_M)
    hit &= cols != rows
    rows, cols = rows[hit], cols[hit]
    if rows.size == 0:
        return lead, best
    dist = np.maximum(lon[hit] - HALF_LENGTH_M, 0.0)
    # Per car the smallest distance, then the lowest body index (argmin's first occurrence).
    pick = np.lexsort((cols, dist, rows))
    rows, cols, dist = rows[pick], cols[pick], dist[pick]
    first = np.ones(rows.size, dtype=bool)
    first[1:] = rows[1:] != rows[:-1]
    lead[rows[first]] = cols[first]
    best[rows[first]] = dist[first]
    return lead, best
