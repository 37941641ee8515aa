"""LateralPlan: the ego's lateral offset d as a C2 function of (unwrapped) s.

A lane change, or the return to a lane centre, is a quintic in s from the current d, d' and
d'' to the target centre with zero slope and curvature, over a distance chosen from the speed
(distance = speed x duration). Before s0 the plan is not defined (callers never ask); after s1
it is the constant target. Working in s (not time) makes the path independent of the speed
profile, so braking during a change only stretches its duration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
# Where the peak curvature is sampled, u in [0, 1]: built once (every plan made reads it).
_PEAK_SAMPLES_U = np.linspace(0.0, 1.0, 21)
_PEAK_SAMPLES_U.flags.writeable = False


@dataclass(frozen=True, slots=True)
class LateralPlan:
    s0_m: float
    s1_m: float
    d_end_m: float
    coef: tuple[float, float, float, float, float, float]  # d(u) = sum coef[k] u^k, u in [0, 1]
    # d past s1: the polynomial at u = 1, evaluated once the way `d` evaluates it (same bits).
    _d_past_end: float = field(init=False, repr=False, compare=False)
    # max |d''(s)| over the plan (sampled): every plan made is asked for it, often per frame.
    _peak_curvature: float = field(init=False, repr=False, compare=False)
    # (s0, s1, d_end, d past s1, c0, ..., c5): the plan as the compiled kernels take it
    # (planner/frame_kernels.py), built once.
    kernel_params: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c0, c1, c2, c3, c4, c5 = self.coef
        u = 1.0
        object.__setattr__(
            self, "_d_past_end", c0 + u * (c1 + u * (c2 + u * (c3 + u * (c4 + u * c5))))
        )
        peak = 0.0
        if self.s1_m > self.s0_m:
            us = _PEAK_SAMPLES_U
            duu = 2 * c2 + us * (6 * c3 + us * (12 * c4 + us * 20 * c5))
            peak = float(np.abs(duu).max()) / (self.length_m * self.length_m)
        object.__setattr__(self, "_peak_curvature", peak)
        params = np.array((self.s0_m, self.s1_m, self.d_end_m, self._d_past_end, *self.coef))
        params.flags.writeable = False  # part of a frozen plan
        object.__setattr__(self, "kernel_params", params)

    @classmethod
    def hold(cls, d_m: float, s_m: float) -> LateralPlan:
        """Stay at d from s on."""
        return cls(s_m, s_m, d_m, (d_m, 0.0, 0.0, 0.0, 0.0, 0.0))

    @classmethod
    def between(
        cls, s0_m: float, d0_m: float, slope0: float, curv0_per_m: float, s1_m: float, d1_m: float
    ) -> LateralPlan:
        """Quintic from (d0, d'(s0), d''(s0)) at s0 to (d1, 0, 0) at s1 (s1 > s0)."""
        length = s1_m - s0_m
        c0 = d0_m
        c1 = slope0 * length
        c2 = 0.5 * curv0_per_m * length * length
        a = d1_m - (c0 + c1 + c2)
        b = -(c1 + 2.0 * c2)
        c = -2.0 * c2
        c3 = 10.0 * a - 4.0 * b + 0.5 * c
        c4 = -15.0 * a + 7.0 * b - c
        c5 = 6.0 * a - 3.0 * b + 0.5 * c
        return cls(s0_m, s1_m, d1_m, (c0, c1, c2, c3, c4, c5))

    @property
    def length_m(self) -> float:
        return self.s1_m - self.s0_m

    def d(self, s_m: ArrayLike) -> FloatArray:
        """d at each s (vectorised)."""
        s = np.asarray(s_m, dtype=np.float64)
        if self.s1_m <= self.s0_m:
            return np.full(s.shape, self.d_end_m)
        if s.ndim == 1 and len(s) and s.min() >= self.s1_m:
            return np.full(s.shape, self._d_past_end)  # a change already done: u = 1 throughout
        u = np.minimum(np.maximum((s - self.s0_m) / self.length_m, 0.0), 1.0)
        c0, c1, c2, c3, c4, c5 = self.coef
        result: FloatArray = c0 + u * (c1 + u * (c2 + u * (c3 + u * (c4 + u * c5))))
        return result

    def derivatives(self, s_m: float) -> tuple[float, float, float]:
        """(d, d'(s), d''(s)) at one s."""
        if self.s1_m <= self.s0_m or s_m >= self.s1_m:
            return self.d_end_m, 0.0, 0.0
        length = self.length_m
        u = max(0.0, (s_m - self.s0_m) / length)
        c0, c1, c2, c3, c4, c5 = self.coef
        d = c0 + u * (c1 + u * (c2 + u * (c3 + u * (c4 + u * c5))))
        du = c1 + u * (2 * c2 + u * (3 * c3 + u * (4 * c4 + u * 5 * c5)))
        duu = 2 * c2 + u * (6 * c3 + u * (12 * c4 + u * 20 * c5))
        return d, du / length, duu / (length * length)

    @property
    def peak_curvature_per_m(self) -> float:
        """max |d''(s)| over the plan (sampled), the lane change's own path curvature."""
        return self._peak_curvature

    def done_at(self, s_m: float) -> bool:
        return s_m >= self.s1_m
