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

import numba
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
    """wire.wire_numbers(v32) for a float32 array (the numbers by `wire_f32_kernel`, the
    values outside its exact range by the printer's rule, `_fallback`)."""
    out, ok, n_bad = wire_f32_kernel(v32)
    result: list[float | str] = out.tolist()
    if n_bad:
        for i in np.flatnonzero(~ok).tolist():
            result[i] = _fallback(float(v32[i]))
    return result


@numba.njit(cache=True)
def wire_f32_kernel(v32: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The reference's steps per value, regrouped (numpy's form of them was this function
    until it was compiled; tests/mock_sim/test_compiled_kernels.py keeps it as the reference):
    its 13 - searchsorted and _POW10[k] are one lookup in `_SCALE` (whose first entry, for
    |v| < 1e-6 where the reference's k < 13 test fails, sends every nonzero magnitude past
    1e7 instead, so the range test alone rejects it and zero still gives 0.0);
    copysign(rint(|v| s) / s, v) is rint(v s) / s (rint and the product are odd functions,
    and no nonzero v in range rounds to 0). Returns the values (-0.0 as 0.0, as the printer
    prints it), which of them are exact (ok) and how many are not."""
    n = v32.size
    out = np.empty(n)
    ok = np.empty(n, dtype=np.bool_)
    n_bad = 0
    n_dec = _DECADES.size
    for i in range(n):
        v = np.float64(v32[i])
        a = abs(v)
        j = 0  # searchsorted(_DECADES, a, side="right"); a NaN goes past the end
        while j < n_dec and not a < _DECADES[j]:
            j += 1
        scale = _SCALE[j]
        m = a * scale
        good = (m >= 1e6 and m < 1e7) or m == 0.0
        ok[i] = good
        if not good:
            n_bad += 1
        out[i] = np.rint(v * scale) / scale + 0.0
    return out, ok, n_bad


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
