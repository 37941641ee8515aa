"""Control values as the simulator stores them: `wire.parse_control_floats` without the
Python-level wrappers around its numpy calls, for `World.apply_control`.

The same operations in the same order as the reference, so the same bits
(tests/mock_sim/test_control_parse.py): np.round with no decimals is np.rint, ndarray.min and
max are minimum.reduce and maximum.reduce, and in the usual branch (every magnitude in
(0, 1e6)) every result is finite by construction, so the reference's finiteness test is left
out there.
"""

from __future__ import annotations

import math

import numpy as np

from mock_sim import wire

_min = np.minimum.reduce
_max = np.maximum.reduce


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
