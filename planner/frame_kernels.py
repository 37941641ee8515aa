"""The lane-keeping frame's compiled loops (numba): spline points and projections, the scene's
numbers, the new path block.

Every frame projects the scene's cars onto the track (planner/scene.py) and places the new path
points along the lateral plan (planner/trajectory.py); as numpy calls on a few dozen values
each, the calls' overhead was most of their cost. These kernels run the same maths point by
point.

Invariant: the same bits as the numpy and Python forms they replace (kept as references in
tests/planner/test_compiled_keep.py): plain IEEE float64 arithmetic in the same order, Python's
float % (numpy's np.mod), truncation for the interval index, numpy's minimum / maximum and
`np.hypot` (the C library's hypot, in numpy and in compiled code alike; CPython's math.hypot is
its own and rounds differently). The tests hold each kernel equal to its own source run by the
interpreter, and each wrapper equal to the form it replaced.

Layout: the `@numba.njit(cache=True)` kernels are the entry points, called from Python; the
helpers they share are `register_jitable` (compiled into each kernel that calls them, and plain
Python functions when called from Python). Everything a kernel calls lives in this file, since
numba's cache notices changes to the kernel's own file only.

`rows` is the track's coefficient table, one row of 14 floats per knot interval
(planner/track.py `_rows`, transposed): x0 y0 x1 y1 x2 y2 x3 y3 2x2 2y2 3x3 3y3 6x3 6y3.
A lateral plan is passed as 10 floats (planner/lateral.py `LateralPlan.kernel_params`).
"""

from __future__ import annotations

import numba
import numpy as np
from numba.extending import register_jitable
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
SENSOR_COLUMNS = 7  # a sensor_fusion row: id, x, y, vx, vy, s, d
SCENE_COLUMNS = 7  # a scene row: id, lane, s, d, gap, speed, speed - ego speed

# ---- the spline ---------------------------------------------------------------------------


@register_jitable
def _interval(n_rows: int, h: float, max_s: float, s: float) -> tuple[int, float]:
    """(knot interval, local parameter t) of s: np.mod, truncation, the last interval's cap."""
    # Inside (0, max_s) the floor modulo is s itself, exactly (fmod is exact): skip its call.
    u = (s if 0.0 < s < max_s else s % max_s) / h
    if not u >= 0.0:  # NaN or infinite s: numpy's form raised (an out-of-range index)
        raise ValueError("spline parameter is not finite")
    k = int(u)
    if k > n_rows - 1:
        k = n_rows - 1
    return k, u - k


@register_jitable
def xy_into(
    rows: FloatArray,
    h: float,
    max_s: float,
    s: FloatArray,
    d: FloatArray,
    x: FloatArray,
    y: FloatArray,
    start: int,
) -> None:
    """x[start + i], y[start + i] = the map point of (s[i], d[i])."""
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
def xy_kernel(rows: FloatArray, h: float, max_s: float, s: FloatArray, d: FloatArray) -> FloatArray:
    """Track._xy: (2, n), the map x and y of each (s[i], d[i])."""
    n = s.shape[0]
    out = np.empty((2, n))
    xy_into(rows, h, max_s, s, d, out[0], out[1], 0)
    return out


@register_jitable
def project_point(
    rows: FloatArray, h: float, max_s: float, x: float, y: float, s: float, iterations: int
) -> tuple[float, float, bool]:
    """Newton on (c(s) - p) . c'(s) = 0 from s for the point (x, y): (s in [0, max_s), d,
    converged: along-track residual < 1e-5 m and |d| < 60 m)."""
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
def project_kernel(
    rows: FloatArray,
    h: float,
    max_s: float,
    px: FloatArray,
    py: FloatArray,
    s_guess: FloatArray,
    iterations: int,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Track._project_checked: `project_point` of each point, (s, d, converged)."""
    n = px.shape[0]
    s_out = np.empty(n)
    d_out = np.empty(n)
    ok = np.empty(n, dtype=np.bool_)
    for i in range(n):
        s_out[i], d_out[i], ok[i] = project_point(
            rows, h, max_s, px[i], py[i], s_guess[i], iterations
        )
    return s_out, d_out, ok


# ---- the scene ----------------------------------------------------------------------------


@register_jitable
def on_road_rows(flat: FloatArray) -> IntArray:
    """Offsets in `flat` (sensor rows of SENSOR_COLUMNS, one after the other) of the rows whose
    simulator d is within [0, 16] (parked cars sit far off the road)."""
    n = flat.shape[0] // SENSOR_COLUMNS
    kept = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        base = i * SENSOR_COLUMNS
        if 0.0 <= flat[base + 6] <= 16.0:
            kept[m] = base
            m += 1
    return kept[:m]


@register_jitable
def scene_rows(
    flat: FloatArray,
    kept: IntArray,
    s: FloatArray,
    d: FloatArray,
    ego_speed: float,
    length: float,
    road: FloatArray,
) -> FloatArray:
    """(1 + cars, SCENE_COLUMNS): row 0 the ego's (s, d, 0, ...), then one row per car on our
    carriageway and within range along the road: (id, lane, s, d, gap, speed, speed -
    ego_speed). s[0], d[0] are the ego's, s[j + 1], d[j + 1] those of the car at offset
    kept[j]. road = (lowest d, highest d, range, lane width, lane count) (planner/scene.py).
    The gap is track.wrap_gap of s - ego s (the same operations), the speed np.hypot(vx, vy),
    the lane lane_of(d)."""
    m = kept.shape[0]
    d_min, d_max, range_m, lane_width, lane_count = road[0], road[1], road[2], road[3], road[4]
    last_lane = int(lane_count) - 1
    out = np.zeros((m + 1, SCENE_COLUMNS))
    ego_s = s[0]
    out[0, 0] = ego_s
    out[0, 1] = d[0]
    half = 0.5 * length
    n = 1
    for j in range(m):
        dj = d[j + 1]
        sj = s[j + 1]
        gap = (sj - ego_s + half) % length - half
        if not (d_min <= dj <= d_max) or abs(gap) > range_m:
            continue
        base = kept[j]
        speed = np.hypot(flat[base + 3], flat[base + 4])
        lane = int(dj // lane_width)
        lane = 0 if lane < 0 else (lane if lane < last_lane else last_lane)
        out[n, 0] = flat[base]
        out[n, 1] = lane
        out[n, 2] = sj
        out[n, 3] = dj
        out[n, 4] = gap
        out[n, 5] = speed
        out[n, 6] = speed - ego_speed
        n += 1
    return out[:n]


@numba.njit(cache=True)
def scene_kernel(
    rows: FloatArray,
    h: float,
    max_s: float,
    ego: FloatArray,
    flat: FloatArray,
    road: FloatArray,
) -> FloatArray:
    """`scene_rows` with every point projected from the simulator's s (a good Newton start,
    within a few metres of ours); ego = (x, y, simulator s, speed). An empty array when one of
    them did not converge: the caller then projects in general."""
    kept = on_road_rows(flat)
    m = kept.shape[0]
    s = np.empty(m + 1)
    d = np.empty(m + 1)
    s[0], d[0], ok = project_point(rows, h, max_s, ego[0], ego[1], ego[2], 2)
    if not ok:
        return np.empty((0, SCENE_COLUMNS))
    for j in range(m):
        base = kept[j]
        s[j + 1], d[j + 1], ok = project_point(
            rows, h, max_s, flat[base + 1], flat[base + 2], flat[base + 5], 2
        )
        if not ok:
            return np.empty((0, SCENE_COLUMNS))
    return scene_rows(flat, kept, s, d, ego[3], max_s, road)


# ---- the path -----------------------------------------------------------------------------


@register_jitable
def plan_d_into(plan: FloatArray, s: FloatArray, out: FloatArray) -> None:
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


@register_jitable
def interp_into(x: FloatArray, xp: FloatArray, fp: FloatArray, out: FloatArray) -> None:
    """np.interp(x, xp, fp) into out, for xp non-decreasing, of 2 points or more: numpy's
    index (the largest j with xp[j] <= x, which its binary_search_with_guess finds), its
    formula and NaN fall-backs, and its end values (fp[0] below xp[0], fp[-1] above xp[-1])."""
    last = xp.shape[0] - 1
    j = 0
    for i in range(x.shape[0]):
        xv = x[i]
        if xv != xv:
            out[i] = xv
            continue
        if xv > xp[last]:
            out[i] = fp[last]
            continue
        if xv < xp[0]:
            out[i] = fp[0]
            continue
        if xp[j] > xv:
            j = 0
        while j < last and xp[j + 1] <= xv:
            j += 1
        if j == last or xp[j] == xv:
            out[i] = fp[j]
            continue
        slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
        value = slope * (xv - xp[j]) + fp[j]
        if value != value:  # numpy: try from the other end, then a flat interval's value
            value = slope * (xv - xp[j + 1]) + fp[j + 1]
            if value != value and fp[j] == fp[j + 1]:
                value = fp[j]
        out[i] = value


@numba.njit(cache=True)
def path_kernel(
    rows: FloatArray,
    h: float,
    max_s: float,
    plan: FloatArray,
    anchor: FloatArray,
    kept: FloatArray,
    v: FloatArray,
    a: FloatArray,
    dist_m: FloatArray,
    grid: FloatArray,
) -> FloatArray:
    """The path block (6, keep + n), rows x, y, s, d, v, a (planner/sent_path.py): the kept
    columns (6, keep) unchanged, then the n new points at cumulative distances dist_m driven
    from anchor = (s, x, y) along `plan` (planner/trajectory.py `extend_path`), with speeds v
    and accelerations a. grid = (margin, step): the arc-length grid along the plan runs to
    span = dist_m[-1] * margin + 1 in max(8, int(span / step) + 2) points, numpy's
    linspace(0, span, num) + s (i * (span / (num - 1)), the last one exactly span); its
    polyline length is a sequential cumsum of hypot (as np.cumsum), s at each distance is
    `interp_into`."""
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
    span = dist_m[n - 1] * grid[0] + 1.0
    if not abs(span) < np.inf:  # int() of it raised in the numpy form
        raise ValueError("planned distance is not finite")
    num = int(span / grid[1]) + 2
    if num < 8:
        num = 8
    step = span / (num - 1)
    s_grid = np.empty(num)
    for i in range(num - 1):
        s_grid[i] = anchor[0] + i * step
    s_grid[num - 1] = anchor[0] + span
    d_grid = np.empty(num)
    plan_d_into(plan, s_grid, d_grid)
    xg = np.empty(num)
    yg = np.empty(num)
    xy_into(rows, h, max_s, s_grid, d_grid, xg, yg, 0)
    xg[0] = anchor[1]
    yg[0] = anchor[2]
    cum = np.empty(num)
    cum[0] = 0.0
    total = 0.0
    for i in range(1, num):
        # np.cumsum is sequential; 0.0 + the first length is that length (lengths are >= 0).
        total += np.hypot(xg[i] - xg[i - 1], yg[i] - yg[i - 1])
        cum[i] = total
    s_new = out[2, keep:]
    interp_into(dist_m, cum, s_grid, s_new)
    d_new = out[3, keep:]
    plan_d_into(plan, s_new, d_new)
    xy_into(rows, h, max_s, s_new, d_new, out[0], out[1], keep)
    return out
