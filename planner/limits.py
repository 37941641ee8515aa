"""The simulator's incident monitors (PROTOCOL.md §7), re-implemented for the planner's tests.

This is the planner's own copy: mock_sim has its own, and the two must agree without sharing
code (a shared bug would be invisible). Input is the sequence of positions the car visits, one
per 0.02 s physics step, exactly as the simulator would store them (use `sim_round` first to
reproduce the simulator's float32 / 7-significant-digit storage of the points we send).

Speed sample k is |p_k - p_{k-1}| / dt (the kinematic body's speed after a MovePosition).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

DT_S = 0.02
SPEED_LIMIT_MPH = 50.0
MPS_TO_MPH = 2.23693629
MAX_STEP_M = SPEED_LIMIT_MPH / MPS_TO_MPH * DT_S  # 0.44704 m
ACCEL_LIMIT_MPS2 = 10.0
JERK_LIMIT_MPS3 = 10.0
WINDOW = 10  # speed/position samples per acceleration evaluation (0.2 s)
JERK_WINDOWS = 5  # acceleration samples per jerk evaluation (1.0 s)

FloatArray = NDArray[np.float64]


def sim_round(values: ArrayLike) -> FloatArray:
    """What the simulator stores for numbers we send: float32, printed with 7 significant digits."""
    v = np.asarray(values, dtype=np.float32).astype(np.float64)
    out = np.zeros_like(v)
    nz = v != 0.0
    exponent = np.floor(np.log10(np.abs(v[nz])))
    scale = 10.0 ** (6 - exponent)
    out[nz] = np.round(v[nz] * scale) / scale
    result: FloatArray = out.astype(np.float32).astype(np.float64)
    return result


def step_lengths_m(x: ArrayLike, y: ArrayLike) -> FloatArray:
    """Distance moved in each physics step."""
    result: FloatArray = np.hypot(np.diff(np.asarray(x, float)), np.diff(np.asarray(y, float)))
    return result


def window_curvature(px: FloatArray, py: FloatArray) -> float:
    """Mean over the 8 triplets of 10 positions of 2 sin(theta) / |p3 - p1|, as the simulator."""
    total = 0.0
    for k in range(len(px) - 2):
        a = (px[k + 1] - px[k], py[k + 1] - py[k])
        b = (px[k + 2] - px[k + 1], py[k + 2] - py[k + 1])
        chord = float(np.hypot(px[k + 2] - px[k], py[k + 2] - py[k]))
        na = float(np.hypot(*a))
        nb = float(np.hypot(*b))
        if na == 0.0 or nb == 0.0:
            continue  # zero-length step: adds 0, still counts in the divisor
        cos_t = max(-1.0, min(1.0, (a[0] * b[0] + a[1] * b[1]) / (na * nb)))
        theta = float(np.arccos(cos_t))
        if chord == 0.0 or theta >= np.pi:
            total += 1_000_000.0
            continue
        total += 2.0 * np.sin(theta) / chord
    return total / (len(px) - 2)


@dataclass(frozen=True)
class MonitorReport:
    """Worst values the simulator's monitors would see over a drive."""

    max_step_m: float
    max_accel_mps2: float
    max_jerk_mps3: float
    accel: tuple[float, ...]  # a_total per window
    jerk: tuple[float, ...]

    @property
    def speed_ok(self) -> bool:
        return self.max_step_m <= MAX_STEP_M

    @property
    def accel_ok(self) -> bool:
        return self.max_accel_mps2 < ACCEL_LIMIT_MPS2

    @property
    def jerk_ok(self) -> bool:
        return self.max_jerk_mps3 < JERK_LIMIT_MPS3

    @property
    def ok(self) -> bool:
        return self.speed_ok and self.accel_ok and self.jerk_ok


def monitor(x: ArrayLike, y: ArrayLike, *, phase: int = 0, from_rest: bool = True) -> MonitorReport:
    """Run the acceleration, jerk and speed monitors over visited positions x[0..n].

    x[0] is the position before the first step. `phase` shifts where the 10-sample windows
    start. With `from_rest=False` the first window only primes the running means (for a drive
    that starts mid-way, where the simulator's zero-initialised means would not apply).
    """
    px = np.asarray(x, dtype=np.float64)
    py = np.asarray(y, dtype=np.float64)
    steps = step_lengths_m(px, py)
    speeds = steps / DT_S  # sample k belongs to position k + 1
    pos_x = px[1:]
    pos_y = py[1:]
    accel: list[float] = []
    v_prev: float | None = 0.0 if from_rest else None
    for start in range(phase, len(speeds) - WINDOW + 1, WINDOW):
        sl = slice(start, start + WINDOW)
        v_mean = float(speeds[sl].mean())
        kappa = window_curvature(pos_x[sl], pos_y[sl])
        if v_prev is not None:
            a_t = (v_mean - v_prev) / (WINDOW * DT_S)
            a_n = v_mean * v_mean * kappa
            accel.append(float(np.hypot(a_t, a_n)))
        v_prev = v_mean
    jerk: list[float] = []
    a_arr = np.asarray(accel)
    # The jerk groups start at an unknown phase too: check every 5-window boundary.
    first = 0 if from_rest else JERK_WINDOWS
    for end in range(JERK_WINDOWS + first, len(a_arr) + 1):
        mean_now = a_arr[end - JERK_WINDOWS : end].mean()
        if end - 2 * JERK_WINDOWS >= 0:
            mean_prev = a_arr[end - 2 * JERK_WINDOWS : end - JERK_WINDOWS].mean()
        elif from_rest and end == JERK_WINDOWS:
            mean_prev = 0.0
        else:
            continue
        jerk.append(float(abs(mean_now - mean_prev) / (JERK_WINDOWS * WINDOW * DT_S)))
    return MonitorReport(
        max_step_m=float(steps.max()) if len(steps) else 0.0,
        max_accel_mps2=max(accel, default=0.0),
        max_jerk_mps3=max(jerk, default=0.0),
        accel=tuple(accel),
        jerk=tuple(jerk),
    )


def monitor_all_phases(x: ArrayLike, y: ArrayLike, *, from_rest: bool = True) -> MonitorReport:
    """The worst figures over the 10 possible window phases (accel and jerk maximised apart)."""
    reports = [monitor(x, y, phase=p, from_rest=from_rest) for p in range(WINDOW)]
    worst = max(reports, key=lambda r: r.max_accel_mps2)
    return MonitorReport(
        max_step_m=worst.max_step_m,
        max_accel_mps2=worst.max_accel_mps2,
        max_jerk_mps3=max(r.max_jerk_mps3 for r in reports),
        accel=worst.accel,
        jerk=max(reports, key=lambda r: r.max_jerk_mps3).jerk,
    )
