"""Compiled forms the simulator used to call, kept for the tests that hold their
replacements to them.

`frame_wire_kernel` was DirectTelemetry's frame kernel in round ten: the frame's float32
numbers, then the wire pass, from the cars' Frenet computed beforehand. Round eleven's
`mock_sim.frame_kernel` does the cars' Frenet and the same two steps in one call, so no product
code calls this one any more.
"""

from __future__ import annotations

import numba
import numpy as np

from mock_sim.wire_fast import FrameCars, _frame_f32, _wire_pass


@numba.njit(cache=True)
def frame_wire_kernel(
    scalars: tuple[float, float, float, float, float, float, float, float],
    cars: FrameCars,
    path: np.ndarray,
    x_at: int,
    y_at: int,
    n_path: int,
) -> tuple[np.ndarray, int]:
    """One telemetry frame's numbers through the wire (`_frame_f32`, then `_wire_pass`): the
    wire's values and how many of them are not exact."""
    out, _, n_bad = _wire_pass(_frame_f32(scalars, cars, path, x_at, y_at, n_path))
    return out, n_bad
