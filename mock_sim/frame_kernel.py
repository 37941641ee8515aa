"""One telemetry frame's numbers in one compiled call, for mock_sim.direct_telemetry.

`frame_kernel` does in one call what two kernels did one after the other: every car's
sensor-fusion Frenet (`fusion_frenet.cars_frenet`, updating CarFrenet's cache) and the frame's
float32 numbers through the wire (`wire_fast._frame_f32`, then `wire_fast._wire_pass`). The
same compiled functions in the same order, so the same bits; what it saves is the calls and
their arguments: the cars' positions, speeds and next-chord flags are read from the traffic
plan's arrays (`TrafficState.frame_arrays`), not passed as the strided views the properties
x, y, v and j_next make, and the track's tables come as one array (CarFrenet.kernel_args).
tests/mock_sim/test_fast_control.py holds it equal to the two kernels (the second one now
tests/mock_sim/reference_kernels.py) and to its source.

Its callees live in mock_sim/fusion_frenet.py and mock_sim/wire_fast.py, and numba's cache
notices changes to the kernel's own file only: their files' stamps are in its closure, which
numba's cache key includes, so editing them recompiles it rather than loading the old code
(as planner/extend_kernel.py does for its callees).
"""

from __future__ import annotations

import os
from typing import Any

import numba
import numpy as np

from mock_sim import fusion_frenet, wire_fast
from mock_sim.fusion_frenet import TABLE_NEAR_D, cars_frenet
from mock_sim.wire_fast import _frame_f32, _wire_pass


def _callee_stamp() -> tuple[int, ...]:
    """(modification time in ns, size) of each file whose functions `frame_kernel` compiles
    in: the stamp numba keeps of a kernel's own file, for the files it does not watch."""
    stamp: list[int] = []
    for module in (fusion_frenet, wire_fast):
        stat = os.stat(str(module.__file__))
        stamp += (stat.st_mtime_ns, stat.st_size)
    return tuple(stamp)


def _compiled(callees: tuple[int, ...]) -> Any:
    """`frame_kernel`, with `callees` in its closure (see the module docstring)."""

    @numba.njit(cache=True)
    def frame_kernel(
        scalars: tuple[float, float, float, float, float, float, float, float],
        pxy: np.ndarray,
        pv: np.ndarray,
        pnext: np.ndarray,
        col: int,
        has_next: bool,
        u: np.ndarray,
        u2: np.ndarray,
        table: np.ndarray,
        near_w: np.ndarray,
        hint: np.ndarray,
        last: np.ndarray,
        path: np.ndarray,
        x_at: int,
        y_at: int,
        n_path: int,
    ) -> tuple[np.ndarray, int]:
        """(the frame's wire values, how many are not exact), as round ten's frame_wire_kernel
        (tests/mock_sim/reference_kernels.py) gave them for the cars at column `col` of the
        plan (x = pxy[0, :, col], y = pxy[1, :, col], v = pv[:, col], on the next chord:
        pnext[:, col] where has_next, else none), their Frenet s and d computed first into
        last[2], last[3] (table, near_w, hint, last: CarFrenet.kernel_args; the table's
        columns are views of cars_frenet's arrays)."""
        _ = callees  # in the closure, hence in the cache key; unused
        xs = pxy[0, :, col]
        ys = pxy[1, :, col]
        wx, wy, reach = table[:, 0], table[:, 1], table[:, 2]
        wp_dir, seg, near_d = table[:, 3:7], table[:, 7:TABLE_NEAR_D], table[:, TABLE_NEAR_D:]
        cars_frenet(
            xs,
            ys,
            wx,
            wy,
            near_d,
            near_w,
            reach,
            wp_dir,
            seg,
            hint,
            last[0],
            last[1],
            last[2],
            last[3],
        )
        on_next = pnext[:, col] if has_next else np.zeros(xs.size, dtype=np.bool_)
        cars = (xs, ys, pv[:, col], on_next, u[0], u[1], u2[0], u2[1], last[2], last[3])
        out, _, n_bad = _wire_pass(_frame_f32(scalars, cars, path, x_at, y_at, n_path))
        return out, n_bad

    return frame_kernel


frame_kernel = _compiled(_callee_stamp())
