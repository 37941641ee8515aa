"""A frame's new path points in one compiled call: the speed profile, then the path block.

LaneChangeController._extend (planner/lane_controller.py) drives the speed profile from the
anchor (planner/speed.py `speed_profile`) and places its distances along the lateral plan
(planner/trajectory.py `extend_path`). Through those two Python wrappers, the argument
building (two arrays from the leaders, 22 arguments, four contiguous copies) and the three
speed arrays boxed for Python and unboxed again cost more than the loops themselves.
`extend_kernel` runs both compiled kernels from compiled code, with the config's numbers
packed once per controller (`extend_constants`).

Invariant: the same bits as `speed_profile` then `extend_path` (tests/planner/
test_extend_kernel.py holds the two equal over arbitrary inputs and over a closed-loop lap).
The kernels it calls live in planner/speed.py and planner/frame_kernels.py, and numba's cache
notices changes to the kernel's own file only: their files' stamps are part of its cache key
(`_callee_stamp`), so that editing them recompiles it rather than loading the old code.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from planner import frame_kernels, speed
from planner.config import PlannerConfig
from planner.frame_kernels import path_kernel
from planner.lateral import LateralPlan
from planner.sent_path import PointState
from planner.speed import DT_S, _profile_kernel, braking_floor, profile_constants
from planner.track import Track
from planner.trajectory import GRID_MARGIN, GRID_STEP_M

FloatArray = NDArray[np.float64]
_PROFILE_CONSTANTS = 12  # profile_constants' count; the path grid's two numbers follow


def extend_constants(config: PlannerConfig) -> FloatArray:
    """The config's numbers `extend_kernel` takes: `profile_constants` for 0.02 s steps, then
    the arc-length grid's (margin, step) (planner/trajectory.py)."""
    numbers = (*profile_constants(config, DT_S), GRID_MARGIN, GRID_STEP_M)
    assert len(numbers) == _PROFILE_CONSTANTS + 2
    return np.array(numbers, dtype=np.float64)


def extend_block(
    track: Track,
    plan: LateralPlan,
    anchor: PointState,
    kept: FloatArray,
    n_new: int,
    leaders: Sequence[tuple[float, float]],
    v_cap: float,
    path_curvature_per_m: float,
    close_follower: bool,
    constants: FloatArray,
) -> FloatArray:
    """The path block (6, keep + n_new), rows x, y, s, d, v, a (planner/sent_path.py): the
    kept points (6, keep) unchanged, then `n_new` new points along `plan` from `anchor`, at
    the speeds of `speed_profile(anchor.v, anchor.a, n_new, leaders, v_cap, config,
    path_curvature_per_m, close_follower)` (constants = extend_constants(config))."""
    return extend_kernel(
        track.kernel_rows,
        track.knot_spacing_m,
        track.max_s,
        plan.kernel_params,
        # The controller's kept columns are a view of the previous block, strided (no copy:
        # the kernel reads them once); empty or all of it, they are contiguous. Two
        # signatures, both compiled on a lap's first frames.
        kept,
        # PointState holds floats (as the planner's other numbers passed on: one signature).
        anchor.s,
        anchor.x,
        anchor.y,
        anchor.v,
        anchor.a,
        max(n_new, 0),
        # One (k, 2) float64 array: (gap, speed) per leader.
        np.array(leaders, dtype=np.float64) if leaders else np.empty((0, 2)),
        v_cap,
        path_curvature_per_m,
        close_follower,
        constants,
    )


def _callee_stamp() -> tuple[int, ...]:
    """(modification time in ns, size) of each file whose kernels `extend_kernel` calls: the
    stamp numba keeps of a kernel's own file, for the files it does not watch."""
    stamp: list[int] = []
    for module in (speed, frame_kernels):
        stat = os.stat(str(module.__file__))
        stamp += (stat.st_mtime_ns, stat.st_size)
    return tuple(stamp)


def _compiled(callees: tuple[int, ...]) -> Any:
    """`extend_kernel`, with `callees` in its closure: numba's cache key includes the values a
    kernel closes over."""

    @numba.njit(cache=True)
    def extend_kernel(
        rows: FloatArray,
        h: float,
        max_s: float,
        plan: FloatArray,
        kept: FloatArray,
        s0: float,
        x0: float,
        y0: float,
        v0: float,
        a0: float,
        n: int,
        leaders: FloatArray,
        v_cap: float,
        path_curvature_per_m: float,
        close_follower: bool,
        constants: FloatArray,
    ) -> FloatArray:
        """`extend_block`'s maths: speed_profile's a_min and `_profile_kernel` from the anchor's
        (v0, a0), then `path_kernel` from its (s0, x0, y0)."""
        _ = callees  # in the closure, hence in the cache key; unused
        c = constants
        budget_sq = c[2]
        noise = c[3]
        max_decel = c[4]
        comfort = c[5]
        # speed.py `braking_floor` at the anchor, as speed_profile takes it.
        a_min = braking_floor(v0 * v0 * path_curvature_per_m + noise, budget_sq, max_decel, comfort)
        k = leaders.shape[0]
        gaps = np.empty(k)
        speeds = np.empty(k)
        for j in range(k):
            gaps[j] = leaders[j, 0]
            speeds[j] = leaders[j, 1]
        v, a, dist = _profile_kernel(
            v0,
            a0,
            n,
            gaps,
            speeds,
            v_cap,
            path_curvature_per_m,
            close_follower,
            DT_S,
            a_min,
            c[0],
            c[1],
            budget_sq,
            noise,
            max_decel,
            comfort,
            c[6],
            c[7],
            c[8],
            c[9],
            c[10],
            c[11],
        )
        anchor = np.empty(3)
        anchor[0] = s0
        anchor[1] = x0
        anchor[2] = y0
        grid = np.empty(2)
        grid[0] = c[_PROFILE_CONSTANTS]
        grid[1] = c[_PROFILE_CONSTANTS + 1]
        return path_kernel(rows, h, max_s, plan, anchor, kept, v, a, dist, grid)

    return extend_kernel


extend_kernel = _compiled(_callee_stamp())
