"""The geometry of new path points: where, in map (x, y), the planned distances fall.

Given the anchor (the last point kept, where the new points continue), the lateral plan d(s)
and the cumulative distances the speed profile drives from the anchor, the points are placed
at those arc lengths along the curve (s, d(s)): a fine grid along the plan, its polyline
length, and linear interpolation of s at each distance. The grid starts at the anchor's own
(x, y), so the path is continuous with the points already sent.

The maths is compiled (planner/frame_kernels.py `path_kernel`), with the new point block
assembled in the same loop. Invariant: the same inputs give the same bits as the numpy
pipeline it replaces (linspace, the spline, diff, hypot, cumsum, interp; kept as the reference
in tests/planner/test_compiled_keep.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.frame_kernels import path_kernel
from planner.lateral import LateralPlan
from planner.sent_path import PointState
from planner.track import Track

FloatArray = NDArray[np.float64]
GRID_STEP_M = 0.5  # spacing of the arc-length grid along the plan
GRID_MARGIN = 1.15  # the grid runs this much (plus 1 m) beyond the last planned distance
_GRID = np.array((GRID_MARGIN, GRID_STEP_M))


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
    at cumulative distances `dist_m` (> 0, increasing) driven from the anchor along `plan`."""
    # One signature per kernel (contiguous float64 arrays): the controller's kept columns
    # are a view of the previous block.
    return path_kernel(
        track.kernel_rows,
        track.knot_spacing_m,
        track.max_s,
        plan.kernel_params,
        np.array((anchor.s, anchor.x, anchor.y)),
        np.ascontiguousarray(kept, dtype=np.float64),
        np.ascontiguousarray(v_mps, dtype=np.float64),
        np.ascontiguousarray(a_mps2, dtype=np.float64),
        np.ascontiguousarray(dist_m, dtype=np.float64),
        _GRID,
    )
