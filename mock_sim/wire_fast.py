"""`wire.wire_numbers` without its per-call overheads: a lean array form and a scalar form.

Both give, value for value and bit for bit, what `wire.wire_numbers` gives (the reference,
kept; tests/mock_sim/test_wire_fast.py holds them equal, NaN, infinities, -0, huge and tiny
numbers included): the same operations in the same order. The array form takes a float32
array (the caller has cast, as the reference does first) and skips the reference's errstate
(no operation left in it can raise a floating-point flag on a float32 input) and np.round's
Python wrapper (np.round with no decimals is np.rint). The scalar form is for one number at a
time, where numpy's per-call cost dominates (a path point arriving): bisect over the same
decade thresholds is searchsorted(side="right"), Python's round() of a float rounds half to
even as np.rint does, and IEEE multiplication and division round alike in both.
"""

from __future__ import annotations

import bisect
import math
import struct

import numpy as np

from mock_sim import wire

_POW10 = wire._POW10
_DECADES = wire._DECADES
_POW10_L: list[float] = wire._POW10.tolist()
_DECADES_L: list[float] = wire._DECADES.tolist()
_F32 = struct.Struct("f")
# _POW10[13 - j] for j = searchsorted(_DECADES, |v|, "right") = 1..13; j = 0 (|v| < 1e-6):
# 1e300, which puts any nonzero float32 magnitude (>= 1.4e-45) beyond the range.
_SCALE = np.concatenate(([1e300], _POW10[13 - np.arange(1, 14)]))


def wire_numbers_f32(v32: np.ndarray) -> list[float | str]:
    """wire.wire_numbers(v32) for a float32 array.

    The reference's steps, regrouped: its 13 - searchsorted and _POW10[k] are one lookup in
    `_SCALE` (whose first entry, for |v| < 1e-6 where the reference's k < 13 test fails,
    sends every nonzero magnitude past 1e7 instead, so the range test alone rejects it and
    zero still gives 0.0); copysign(rint(|v| s) / s, v) is rint(v s) / s (rint and the
    product are odd functions, and no nonzero v in range rounds to 0)."""
    v = v32.astype(np.float64)
    a = np.abs(v)
    scale = _SCALE[np.searchsorted(_DECADES, a, side="right")]
    m = a * scale
    ok = (m >= 1e6) & (m < 1e7)
    out = np.rint(v * scale)
    out /= scale
    out += 0.0  # -0.0 (v = -0.0) becomes 0.0, as the printer prints it
    result: list[float | str] = out.tolist()
    size = ok.size
    if np.count_nonzero(ok) != size:
        ok |= m == 0.0
        if np.count_nonzero(ok) != size:
            for i in np.flatnonzero(~ok).tolist():
                result[i] = _fallback(float(v[i]))
    return result


def _fallback(f: float) -> float | str:
    """The reference's answer for a float32 value outside its exact range: the printer's."""
    decoded = wire.round_like_wire(f)
    if math.isnan(decoded):
        return "NaN"
    if math.isinf(decoded):
        return "INFINITY"
    return float(decoded)


def wire_number(value: float) -> float | str:
    """wire.wire_numbers([value])[0] for one number."""
    try:
        (f,) = _F32.unpack(_F32.pack(value))  # float32(value), as the reference casts
    except (OverflowError, TypeError, struct.error):
        return wire.wire_numbers([value])[0]  # beyond float32 (numpy's cast gives inf) etc.
    a = abs(f)
    k = 13 - bisect.bisect_right(_DECADES_L, a)
    scale = _POW10_L[k]
    m = a * scale
    if (1e6 <= m < 1e7 and k < 13) or a == 0.0:
        return math.copysign(round(m) / scale, f) + 0.0
    return _fallback(f)
