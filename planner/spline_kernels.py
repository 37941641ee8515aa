"""The track's spline maths as compiled loops (numba): points, projections, new path points.

Every frame projects the scene's cars onto the track (planner/scene.py) and places the new
path points along the lateral plan (planner/trajectory.py); as numpy calls on a few dozen
values each, the calls' overhead was most of their cost. These kernels run the same maths
point by point.

Invariant: the same bits as the numpy forms they replace (planner/track.py `_project_checked`,
and the numpy `_xy` and path placement kept in the tests): plain IEEE float64 arithmetic in
the same order, Python's float % (numpy's np.mod), truncation for the interval index, numpy's
minimum / maximum, and `np.hypot` (the C library's hypot, in numpy and in compiled code alike;
CPython's math.hypot is its own and rounds differently). Tests:
tests/planner/test_compiled_keep.py (each kernel against its own source, and the wrappers
against the numpy forms).

`rows` is the track's coefficient table, one row of 14 floats per knot interval
(planner/track.py `_rows`, transposed): x0 y0 x1 y1 x2 y2 x3 y3 2x2 2y2 3x3 3y3 6x3 6y3.
A lateral plan is passed as 10 floats (planner/lateral.py `LateralPlan.kernel_params`).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@numba.njit(cache=True)
def _interval(n_rows: int, h: float, max_s: float, s: float) -> tuple[int, float]:
    """(knot interval, local parameter t) of s: np.mod, truncation, the last interval's cap."""
    u = (s % max_s) / h
    if not u >= 0.0:  # NaN or infinite s: numpy's form raised (an out-of-range index)
        raise ValueError("spline parameter is not finite")
    k = int(u)
    if k > n_rows - 1:
        k = n_rows - 1
    return k, u - k


@numba.njit(cache=True)
def xy_kernel(
    rows: FloatArray, h: float, max_s: float, s: FloatArray, d: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Track._xy: map (x, y) of each (s[i], d[i])."""
    n = s.shape[0]
    x = np.empty(n)
    y = np.empty(n)
    _xy_into(rows, h, max_s, s, d, x, y, 0)
    return x, y


@numba.njit(cache=True)
def _xy_into(
    rows: FloatArray,
    h: float,
    max_s: float,
    s: FloatArray,
    d: FloatArray,
    x: FloatArray,
    y: FloatArray,
    start: int,
) -> None:
    """x[start + i], y[start + i] = to_xy(s[i], d[i])."""
    n_rows = rows.shape[0]
    for i in range(s.shape[0]):
        k, t = _interval(n_rows, h, max_s, s[i])
        r = rows[k]
        px = ((r[6] * t + r[4]) * t + r[2]) * t + r[0]
        py = ((r[7] * t + r[5]) * t + r[3]) * t + r[1]
        tx = (r[10] * t + r[8]) * t + r[2]
        ty = (r[11] * t + r[9]) * t + r[3]
        norm = np.hypot(tx, ty)
        # Right-hand normal of the tangent (tx, ty) is (ty, -tx).
        x[start + i] = px + d[i] * ty / norm
        y[start + i] = py - d[i] * tx / norm


@numba.njit(cache=True)
def project_kernel(
    rows: FloatArray,
    h: float,
    max_s: float,
    px: FloatArray,
    py: FloatArray,
    s_guess: FloatArray,
    iterations: int,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Track._project_checked: Newton on (c(s) - p) . c'(s) = 0 from s_guess; (s in
    [0, max_s), d, converged: along-track residual < 1e-5 m and |d| < 60 m)."""
    n = px.shape[0]
    s_out = np.empty(n)
    d_out = np.empty(n)
    ok = np.empty(n, dtype=np.bool_)
    for i in range(n):
        s_out[i], d_out[i], ok[i] = project_point(
            rows, h, max_s, px[i], py[i], s_guess[i], iterations
        )
    return s_out, d_out, ok


@numba.njit(cache=True)
def project_point(
    rows: FloatArray, h: float, max_s: float, x: float, y: float, s: float, iterations: int
) -> tuple[float, float, bool]:
    """`project_kernel` of one point: (s, d, converged)."""
    n_rows = rows.shape[0]
    hh = h * h
    for _ in range(iterations):
        k, t = _interval(n_rows, h, max_s, s)
        r = rows[k]
        rx = ((r[6] * t + r[4]) * t + r[2]) * t + r[0] - x
        ry = ((r[7] * t + r[5]) * t + r[3]) * t + r[1] - y
        c1x = ((r[10] * t + r[8]) * t + r[2]) / h
        c1y = ((r[11] * t + r[9]) * t + r[3]) / h
        c2x = (r[12] * t + r[8]) / hh
        c2y = (r[13] * t + r[9]) / hh
        f = rx * c1x + ry * c1y
        fp = (c1x * c1x + c1y * c1y) + (rx * c2x + ry * c2y)
        step = f / (fp if fp > 0.1 else 0.1)  # np.where(fp > 0.1, fp, 0.1)
        # np.minimum(np.maximum(step, -h), h), NaN kept.
        if step > h:
            step = h
        elif step < -h:
            step = -h
        s = s - step
    k, t = _interval(n_rows, h, max_s, s)
    r = rows[k]
    rx = x - (((r[6] * t + r[4]) * t + r[2]) * t + r[0])
    ry = y - (((r[7] * t + r[5]) * t + r[3]) * t + r[1])
    tx = (r[10] * t + r[8]) * t + r[2]
    ty = (r[11] * t + r[9]) * t + r[3]
    norm = np.hypot(tx, ty)
    d = (rx * ty - ry * tx) / norm
    along = abs(rx * tx + ry * ty) / norm
    return s % max_s, d, along < 1e-5 and abs(d) < 60.0


@numba.njit(cache=True)
def _plan_d_into(plan: FloatArray, s: FloatArray, out: FloatArray) -> None:
    """LateralPlan.d: out[i] = d(s[i]); plan = (s0, s1, d_end, d_past_end, c0, ..., c5)."""
    n = s.shape[0]
    s0 = plan[0]
    s1 = plan[1]
    if s1 <= s0:
        for i in range(n):
            out[i] = plan[2]
        return
    if n:
        lowest = s[0]
        for i in range(1, n):
            if s[i] < lowest or s[i] != s[i]:  # np.min propagates NaN
                lowest = s[i]
        if lowest >= s1:  # a change already done: u = 1 throughout
            for i in range(n):
                out[i] = plan[3]
            return
    length = s1 - s0
    c0 = plan[4]
    c1 = plan[5]
    c2 = plan[6]
    c3 = plan[7]
    c4 = plan[8]
    c5 = plan[9]
    for i in range(n):
        u = (s[i] - s0) / length
        if not (u >= 0.0 or u != u):  # np.maximum(u, 0.0)
            u = 0.0
        if not (u <= 1.0 or u != u):  # np.minimum(u, 1.0)
            u = 1.0
        out[i] = c0 + u * (c1 + u * (c2 + u * (c3 + u * (c4 + u * c5))))


@numba.njit(cache=True)
def path_kernel(
    rows: FloatArray,
    h: float,
    max_s: float,
    plan: FloatArray,
    anchor_s: float,
    anchor_x: float,
    anchor_y: float,
    kept: FloatArray,
    v: FloatArray,
    a: FloatArray,
    dist_m: FloatArray,
    margin: float,
    step_m: float,
) -> FloatArray:
    """The path block (6, keep + n), rows x, y, s, d, v, a (planner/sent_path.py): the kept
    columns unchanged, then the n new points at cumulative distances dist_m driven from the
    anchor along `plan` (planner/trajectory.py `extend_path`), with speeds v and
    accelerations a (`kept` may have no columns). The grid is numpy's linspace(0, span, num)
    + s (i * step, the last one exactly span), its polyline length a sequential cumsum of
    hypot, and s at each distance numpy's interp (the same index rule, the same formula and
    its NaN fall-backs)."""
    keep = kept.shape[1]
    n = dist_m.shape[0]
    out = np.empty((6, keep + n))
    for r in range(6):
        for i in range(keep):
            out[r, i] = kept[r, i]
    for i in range(n):
        out[4, keep + i] = v[i]
        out[5, keep + i] = a[i]
    if n == 0:
        return out
    span = dist_m[n - 1] * margin + 1.0
    if not abs(span) < np.inf:  # int() of it raised in the numpy form
        raise ValueError("planned distance is not finite")
    num = int(span / step_m) + 2
    if num < 8:
        num = 8
    step = span / (num - 1)
    s_grid = np.empty(num)
    for i in range(num - 1):
        s_grid[i] = anchor_s + i * step
    s_grid[num - 1] = anchor_s + span
    d_grid = np.empty(num)
    _plan_d_into(plan, s_grid, d_grid)
    xg = np.empty(num)
    yg = np.empty(num)
    _xy_into(rows, h, max_s, s_grid, d_grid, xg, yg, 0)
    xg[0] = anchor_x
    yg[0] = anchor_y
    cum = np.empty(num)
    cum[0] = 0.0
    total = 0.0
    for i in range(1, num):
        # np.cumsum is sequential; 0.0 + the first length is that length (lengths are >= 0).
        total += np.hypot(xg[i] - xg[i - 1], yg[i] - yg[i - 1])
        cum[i] = total
    s_new = out[2, keep:]
    last = num - 1
    j = 0
    for i in range(n):
        xv = dist_m[i]
        if xv != xv:
            s_new[i] = xv
            continue
        if xv > cum[last]:
            s_new[i] = s_grid[last]
            continue
        if xv < cum[0]:
            s_new[i] = s_grid[0]
            continue
        # The largest j with cum[j] <= xv (numpy's binary_search_with_guess finds this one).
        if cum[j] > xv:
            j = 0
        while j < last and cum[j + 1] <= xv:
            j += 1
        if j == last or cum[j] == xv:
            s_new[i] = s_grid[j]
            continue
        slope = (s_grid[j + 1] - s_grid[j]) / (cum[j + 1] - cum[j])
        value = slope * (xv - cum[j]) + s_grid[j]
        if value != value:  # numpy: try from the other end, then a flat interval's value
            value = slope * (xv - cum[j + 1]) + s_grid[j + 1]
            if value != value and s_grid[j] == s_grid[j + 1]:
                value = s_grid[j]
        s_new[i] = value
    d_new = out[3, keep:]
    _plan_d_into(plan, s_new, d_new)
    _xy_into(rows, h, max_s, s_new, d_new, out[0], out[1], keep)
    return out
