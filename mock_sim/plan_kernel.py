"""Traffic `_plan` compiled (numba): every car's speed and position for each tick of a block,
and the ego's collision candidates over the block (`near_kernel`).

`plan_kernel` does what mock_sim.traffic_state's _plan did in numpy, element by element: the
same operations in the same order (tests/mock_sim/test_compiled_kernels.py compares it with
its own source and with the numpy form). numpy's cumsum along a row is a sequential sum, and
np.minimum / np.maximum are spelled out with numpy's answers for NaN (NaN wins) and for two
zeros (the second argument wins): `np_min`, `np_max`.
"""

from __future__ import annotations

import numba
import numpy as np
from numba.extending import register_jitable

from mock_sim.traffic_config import (
    BRAKE_FULL_MPS2,
    DRAG_PER_S,
    DT_S,
    LANE_CHANGE_RATE_MPS,
    MPS_TO_MPH,
)


@register_jitable  # compiled into the kernels that call it
def np_min(a: float, b: float) -> float:
    """np.minimum(a, b) on two floats: a NaN wins; of two equal values (0.0, -0.0) the second."""
    return a if (a < b or a != a) else b


@register_jitable  # compiled into the kernels that call it
def np_max(a: float, b: float) -> float:
    """np.maximum(a, b) on two floats: a NaN wins; of two equal values (0.0, -0.0) the second."""
    return a if (a > b or a != a) else b


@numba.njit(cache=True)
def plan_kernel(
    pv_old: np.ndarray,
    col: int,
    desired: np.ndarray,
    gain: np.ndarray,
    safe: np.ndarray,
    vmax: np.ndarray,
    f: np.ndarray,
    length: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    a2: np.ndarray,
    u2: np.ndarray,
    lat: np.ndarray,
    lat_target: np.ndarray,
    m: int,
    changing: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The block plan of m ticks from the speeds in column `col` of pv_old (n, m_old).

    Per car: desired_mph, accel gain, safe_accel, vmax, chord fraction f and length; a, u
    (2, n): the current chord's start and unit direction, a2, u2 the next chord's; lat and
    lat_target (read while `changing`). Returns pv, pd, on_next (n, m), pxy (2, n, m) and
    plat ((n, m) while any car changes lanes, else a (1, 1) zero)."""
    n = pv_old.shape[0]
    ax, ay, ux, uy = a[0], a[1], u[0], u[1]
    ax2, ay2, ux2, uy2 = a2[0], a2[1], u2[0], u2[1]
    pv = np.empty((n, m))
    pd = np.empty((n, m))
    on_next = np.empty((n, m), dtype=np.bool_)
    pxy = np.empty((2, n, m))
    plat = np.zeros((n, m)) if changing else np.zeros((1, 1))
    for i in range(n):
        v0 = pv_old[i, col]
        err = desired[i] - v0 * MPS_TO_MPH
        accel = np_min(err * 0.04, 1.0) * gain[i] if err > 0.0 else 0.0
        accel = accel + np_max(np_min(err, 0.0), -1.0) * BRAKE_FULL_MPS2
        accel = accel - DRAG_PER_S * v0
        accel = np_min(accel, safe[i])
        start = f[i] * length[i]
        total = 0.0
        for c in range(m):
            t = DT_S * float(c + 1)
            v = np_max(np_min(v0 + accel * t, vmax[i]), 0.0)
            pv[i, c] = v
            total = v if c == 0 else total + v
            d = start + total * DT_S
            pd[i, c] = d
            over = d - length[i]
            nxt = over >= 0.0
            on_next[i, c] = nxt
            if nxt:
                x = ax2[i] + ux2[i] * over
                y = ay2[i] + uy2[i] * over
            else:
                x = ax[i] + ux[i] * d
                y = ay[i] + uy[i] * d
            if changing:
                reach = LANE_CHANGE_RATE_MPS * t
                shift = np_min(np_max(lat_target[i] - lat[i], -reach), reach)
                plat[i, c] = shift
                # Shift right of the chord direction (ux, uy) -> (uy, -ux).
                x = x + shift * uy[i]
                y = y - shift * ux[i]
            pxy[0, i, c] = x
            pxy[1, i, c] = y
    return pv, pd, on_next, pxy, plat


@numba.njit(cache=True)
def near_kernel(pxy: np.ndarray, active: np.ndarray, x: float, y: float, r2: float) -> np.ndarray:
    """The active cars whose planned positions (pxy (2, n, m)) come within sqrt(r2) of (x, y)
    at some column: numpy's minimum.reduce of dx * dx + dy * dy over the row, <= r2 (a NaN in
    the row makes the minimum NaN: not near). Ascending indices, as nonzero gives them."""
    n, m = pxy.shape[1], pxy.shape[2]
    near = np.zeros(n, dtype=np.bool_)
    count = 0
    for i in range(n):
        if not active[i]:
            continue
        hit = False
        for c in range(m):
            dx = pxy[0, i, c] - x
            dy = pxy[1, i, c] - y
            d2 = dx * dx + dy * dy
            if d2 != d2:
                hit = False
                break
            if d2 <= r2:
                hit = True
        if hit:
            near[i] = True
            count += 1
    out = np.empty(count, dtype=np.int64)
    k = 0
    for i in range(n):
        if near[i]:
            out[k] = i
            k += 1
    return out


@numba.njit(cache=True)
def commit_kernel(
    pd: np.ndarray,
    pnext: np.ndarray,
    j: int,
    length: np.ndarray,
    length2: np.ndarray,
    k: np.ndarray,
    next_wp: np.ndarray,
    a: np.ndarray,
    a2: np.ndarray,
    u: np.ndarray,
    u2: np.ndarray,
    lat: np.ndarray,
    track_xy: np.ndarray,
    track_nxy: np.ndarray,
) -> tuple[np.ndarray, bool]:
    """TrafficState._commit's chord part for the plan's column j: (f, True) with f = the
    fraction along each car's chord, the cars that crossed onto their next chord moved to it
    in place (k, a, u, length from the next chord; the new next chord k -> k + 1 at the car's
    lane offset into a2, u2, length2), as _commit and _cross_few do, the same operations in
    the same order (np.hypot: the C library's, in numba and numpy alike). (f, False), having
    changed nothing, where a length is 0 (numpy's division and Python's differ there: the
    caller's numpy form decides)."""
    n = length.size
    f = np.empty(n)
    for i in range(n):
        if length[i] == 0.0:
            return f, False
        if pnext[i, j]:  # the crossing below would divide by these
            chord = _chord_from(next_wp[k[i]], lat[i], next_wp, track_xy, track_nxy)[4]
            if length2[i] == 0.0 or chord == 0.0:
                return f, False
    for i in range(n):
        f[i] = pd[i, j] / length[i]
    for i in range(n):
        if not pnext[i, j]:
            continue
        over = pd[i, j] - length[i]
        k[i] = next_wp[k[i]]
        # The old next chord becomes the current one.
        a[0, i], a[1, i] = a2[0, i], a2[1, i]
        u[0, i], u[1, i] = u2[0, i], u2[1, i]
        new_length = length2[i]
        length[i] = new_length
        # The new next chord, k -> k + 1, at the car's lane offset.
        p1x, p1y, dx, dy, chord = _chord_from(k[i], lat[i], next_wp, track_xy, track_nxy)
        a2[0, i], a2[1, i] = p1x, p1y
        u2[0, i], u2[1, i] = dx / chord, dy / chord
        length2[i] = chord
        f[i] = over / new_length
    return f, True


@register_jitable  # compiled into the kernels that call it
def _chord_from(
    k1: int, la: float, next_wp: np.ndarray, track_xy: np.ndarray, track_nxy: np.ndarray
) -> tuple[float, float, float, float, float]:
    """The chord from waypoint k1 to the next at lane offset la: (start x, y, the difference
    x, y, its length), as TrafficState._chord computes them."""
    k2 = next_wp[k1]
    p1x = track_xy[0, k1] + track_nxy[0, k1] * la
    p1y = track_xy[1, k1] + track_nxy[1, k1] * la
    dx = track_xy[0, k2] + track_nxy[0, k2] * la - p1x
    dy = track_xy[1, k2] + track_nxy[1, k2] * la - p1y
    return p1x, p1y, dx, dy, np.hypot(dx, dy)
