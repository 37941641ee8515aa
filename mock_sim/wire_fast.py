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
from numba.extending import register_jitable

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
    values outside its exact range by the printer's rule, `wire_fallback`)."""
    out, ok, n_bad = wire_f32_kernel(v32)
    result: list[float | str] = out.tolist()
    if n_bad:
        for i in np.flatnonzero(~ok).tolist():
            result[i] = wire_fallback(float(v32[i]))
    return result


# Per car: x, y, speed, on its next chord, the unit headings (ux, uy) of its chord and
# (ux2, uy2) of the next one, and its Frenet s and d (float64 arrays; on_next bool).
FrameCars = tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
]


@numba.njit(cache=True)
def wire_f32_kernel(v32: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """`_wire_pass` over a float32 array."""
    return _wire_pass(v32)


@numba.njit(cache=True)
def wire_pair_kernel(x: float, y: float) -> tuple[float, float, bool]:
    """`_wire_value` of float32(x) and of float32(y): both values, and whether both are exact
    (else `wire_number` says them)."""
    wx, x_exact = _wire_value(np.float64(np.float32(x)))
    wy, y_exact = _wire_value(np.float64(np.float32(y)))
    return wx, wy, x_exact and y_exact


@numba.njit(cache=True)
def frame_f32_kernel(
    scalars: tuple[float, float, float, float, float, float, float, float],
    cars: FrameCars,
    path: np.ndarray,
    x_at: int,
    y_at: int,
    n_path: int,
) -> np.ndarray:
    """`_frame_f32` alone: a frame's float32 numbers, for `wire_numbers_f32`."""
    return _frame_f32(scalars, cars, path, x_at, y_at, n_path)


@register_jitable  # compiled into the kernels that call it
def _frame_f32(
    scalars: tuple[float, float, float, float, float, float, float, float],
    cars: FrameCars,
    path: np.ndarray,
    x_at: int,
    y_at: int,
    n_path: int,
) -> np.ndarray:
    """One telemetry frame's numbers as float32, in mock_sim.direct_telemetry's order: the 8
    scalars, then per car x, y, vx, vy, s, d as columns, then the path's x and y
    (path[x_at : x_at + n_path], path[y_at : y_at + n_path]). The steps its numpy form took,
    in the same order: each velocity is the unit heading of the car's chord (the next one
    where `on_next`) times its speed, as TrafficState.velocity_rows; every number is cast to
    float32 (np.concatenate's cast); a non-finite Frenet value becomes float32's
    np.nan_to_num (NaN 0, an infinity the largest float32 of its sign)."""
    car_x, car_y, car_v, on_next, ux, uy, ux2, uy2, car_s, car_d = cars
    n = car_x.size
    v32 = np.empty(8 + 6 * n + 2 * n_path, dtype=np.float32)
    for k in range(8):
        v32[k] = scalars[k]
    big = np.float32(3.4028234663852886e38)  # np.finfo(np.float32).max
    for k in range(n):
        v32[8 + k] = car_x[k]
        v32[8 + n + k] = car_y[k]
        if on_next[k]:
            v32[8 + 2 * n + k] = ux2[k] * car_v[k]
            v32[8 + 3 * n + k] = uy2[k] * car_v[k]
        else:
            v32[8 + 2 * n + k] = ux[k] * car_v[k]
            v32[8 + 3 * n + k] = uy[k] * car_v[k]
        for at, value in ((8 + 4 * n + k, car_s[k]), (8 + 5 * n + k, car_d[k])):
            f = np.float32(value)
            if f != f:
                f = np.float32(0.0)
            elif f == np.inf:
                f = big
            elif f == -np.inf:
                f = -big
            v32[at] = f
    at = 8 + 6 * n
    for k in range(n_path):
        v32[at + k] = path[x_at + k]
        v32[at + n_path + k] = path[y_at + k]
    return v32


@register_jitable  # compiled into the kernels that call it
def _wire_pass(v32: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The reference's steps per value (`_wire_value`) over a float32 array: the values (-0.0
    as 0.0, as the printer prints it), which of them are exact (ok) and how many are not."""
    n = v32.size
    out = np.empty(n)
    ok = np.empty(n, dtype=np.bool_)
    n_bad = 0
    for i in range(n):
        value, good = _wire_value(np.float64(v32[i]))
        out[i] = value
        ok[i] = good
        if not good:
            n_bad += 1
    return out, ok, n_bad


@register_jitable  # compiled into the kernels that call it
def _wire_value(v: float) -> tuple[float, bool]:
    """The reference's steps for one float32 value (as a float64), regrouped (numpy's form
    of them was wire_f32_kernel until it was compiled; tests/mock_sim/test_compiled_kernels.py
    keeps it as the reference): its 13 - searchsorted and _POW10[k] are one lookup in
    `_SCALE` (whose first entry, for |v| < 1e-6 where the reference's k < 13 test fails,
    sends every nonzero magnitude past 1e7 instead, so the range test alone rejects it and
    zero still gives 0.0); copysign(rint(|v| s) / s, v) is rint(v s) / s (rint and the
    product are odd functions, and no nonzero v in range rounds to 0). Returns the value
    (-0.0 as 0.0) and whether it is exact."""
    a = abs(v)
    # searchsorted(_DECADES, a, side="right"): how many thresholds are at or below a (a NaN
    # is below none, so it stays past the end), counted from the top: a frame's numbers are
    # mostly map coordinates (1e3) and speeds (1e1), a few steps from there.
    j = _DECADES.size
    while j > 0 and a < _DECADES[j - 1]:
        j -= 1
    scale = _SCALE[j]
    m = a * scale
    good = (m >= 1e6 and m < 1e7) or m == 0.0
    return np.rint(v * scale) / scale + 0.0, good


def wire_fallback(f: float) -> float | str:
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
    return wire_fallback(f)
