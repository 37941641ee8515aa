"""The geometry of new path points: where, in map (x, y), the planned distances fall.

Given the anchor (the last point kept, where the new points continue), the lateral plan d(s)
and the cumulative distances the speed profile drives from the anchor, the points are placed
at those arc lengths along the curve (s, d(s)): a fine grid along the plan, its polyline
length, and linear interpolation of s at each distance. The grid starts at the anchor's own
(x, y), so the path is continuous with the points already sent.

Invariant: the same inputs give the same bits as numpy's linspace / diff / interp pipeline it
replaces (the grid is numpy's linspace formula on a cached ramp).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.lateral import LateralPlan
from planner.sent_path import PointState
from planner.spline_kernels import path_kernel
from planner.track import Track

FloatArray = NDArray[np.float64]
GRID_STEP_M = 0.5  # spacing of the arc-length grid along the plan
GRID_MARGIN = 1.15  # the grid runs this much (plus 1 m) beyond the last planned distance

_RAMP = np.arange(512, dtype=np.float64)  # 0, 1, 2, ...: numpy's linspace is ramp * step


def _linspace(stop: float, num: int) -> FloatArray:
    """np.linspace(0.0, stop, num) for stop > 0, num >= 2, without its Python overhead."""
    if num > len(_RAMP):
        return np.linspace(0.0, stop, num)
    grid = _RAMP[:num] * (stop / (num - 1))
    grid[-1] = stop
    return grid


def place_points(
    track: Track, plan: LateralPlan, anchor: PointState, dist_m: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(s, d, x, y) of the points at cumulative distances `dist_m` (> 0, increasing) driven
    from the anchor along `plan` (the geometry of `extend_path`)."""
    none = np.empty((6, 0))
    zeros = np.zeros(len(dist_m))
    block = extend_path(track, plan, anchor, none, zeros, zeros, dist_m)
    return block[2], block[3], block[0], block[1]


def extend_path(
    track: Track,
    plan: LateralPlan,
    anchor: PointState,
    kept: FloatArray,
    v_mps: FloatArray,
    a_mps2: FloatArray,
    dist_m: FloatArray,
) -> FloatArray:
    """The path block (6, keep + n), rows x, y, s, d, v, a (planner/sent_path.py): the kept
    points (6, keep) unchanged, then new points with speeds `v_mps`, accelerations `a_mps2`
    at cumulative distances `dist_m` driven from the anchor along `plan`. Compiled
    (planner/spline_kernels.py `path_kernel`): the bits of `place_points_numpy`."""
    return path_kernel(
        track.kernel_rows,
        track.knot_spacing_m,
        track.max_s,
        plan.kernel_params,
        anchor.s,
        anchor.x,
        anchor.y,
        kept,
        v_mps,
        a_mps2,
        dist_m,
        GRID_MARGIN,
        GRID_STEP_M,
    )


def place_points_numpy(
    track: Track, plan: LateralPlan, anchor: PointState, dist_m: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """`place_points` in numpy: linspace, diff, hypot, cumsum, interp (its reference form)."""
    span = float(dist_m[-1]) * GRID_MARGIN + 1.0
    s_grid = anchor.s + _linspace(span, max(8, int(span / GRID_STEP_M) + 2))
    xg, yg = track._xy_numpy(s_grid, plan.d(s_grid))
    xg[0] = anchor.x
    yg[0] = anchor.y
    cum = np.empty(len(s_grid))
    cum[0] = 0.0
    np.cumsum(np.hypot(xg[1:] - xg[:-1], yg[1:] - yg[:-1]), out=cum[1:])
    s_new = np.interp(dist_m, cum, s_grid)
    d_new = plan.d(s_new)
    x_new, y_new = track._xy_numpy(s_new, d_new)
    return s_new, d_new, x_new, y_new
