"""The simulator's incident monitors (PROTOCOL.md §7), as pure maths plus a per-tick state.

Invariant: these are ground truth kept by the simulator and never sent on the wire. Speeds are
m/s, dt = 0.02 s. Incidents are counted as events: a rising edge of each flag (a flag that
stays raised for many ticks counts once).

- acceleration: every 10 ticks over the last 10 samples, a_T = (mean v - previous mean v)/0.2
  (previous mean starts at 0), a_N = mean v^2 * mean curvature of the 8 position triplets,
  flag when sqrt(a_T^2 + a_N^2) >= 10; the flag holds until the next evaluation.
- jerk: every 5 acceleration values, (mean of the 5 - previous mean)/1.0 s, flag when
  |jerk| >= 10; held until the next evaluation.
- speed: every tick, flag when speed > 50 MPH.
- lane: every tick, flag when d < 0.8 or d > 11.2, or after more than 150 consecutive ticks
  with 3.2 < d < 4.8 or 7.2 < d < 8.8.
- collision: 4.47 x 2.43 m oriented boxes centred 0.157 m behind (x, y) along the heading.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
from numba.extending import register_jitable

DT_S = 0.02
MPS_TO_MPH = 2.23693629
ACCEL_WINDOW = 10
JERK_WINDOW = 5
MAX_ACCEL_MPS2 = 10.0
MAX_JERK_MPS3 = 10.0
SPEED_LIMIT_MPH = 50.0
STRADDLE_LIMIT_TICKS = 150
CAR_LENGTH_M = 4.47
CAR_WIDTH_M = 2.43
BOX_BACK_OFFSET_M = 0.157
# A triplet with theta = 180 degrees or |p3 - p1| = 0 adds this to the curvature sum.
DEGENERATE_CURVATURE = 1_000_000.0

Point = tuple[float, float]


def triplet_curvature(p1: Point, p2: Point, p3: Point) -> float:
    """2 sin(theta) / |p3 - p1| with theta the unsigned turn angle at p2 (simulator's rule)."""
    ax, ay = p2[0] - p1[0], p2[1] - p1[1]
    bx, by = p3[0] - p2[0], p3[1] - p2[1]
    la, lb = math.hypot(ax, ay), math.hypot(bx, by)
    if la == 0.0 or lb == 0.0:
        return 0.0
    chord = math.hypot(p3[0] - p1[0], p3[1] - p1[1])
    cos_t = max(-1.0, min(1.0, (ax * bx + ay * by) / (la * lb)))
    theta = math.acos(cos_t)
    if chord == 0.0 or theta >= math.pi:
        return DEGENERATE_CURVATURE
    return 2.0 * math.sin(theta) / chord


def mean_curvature(points: Sequence[Point]) -> float:
    """Mean over the consecutive triplets (8 for a 10-sample window).

    triplet_curvature inlined (the monitors run every tick): the same operations in the same
    order, so the same bits (tests/mock_sim/test_monitors.py compares the two)."""
    count = len(points) - 2
    values = []
    hypot, acos, sin, pi = math.hypot, math.acos, math.sin, math.pi
    (x1, y1), (x2, y2) = points[0], points[1]
    ax, ay = x2 - x1, y2 - y1
    la = hypot(ax, ay)
    for i in range(2, count + 2):
        x3, y3 = points[i]
        bx, by = x3 - x2, y3 - y2
        lb = hypot(bx, by)
        if la == 0.0 or lb == 0.0:
            values.append(0.0)
        else:
            chord = hypot(x3 - x1, y3 - y1)
            # max(-1.0, min(1.0, c)) spelled out (no builtin calls): min(a, b) is b only
            # when b < a, max(a, b) only when b > a, so NaN and -0.0 give the same answer.
            c = (ax * bx + ay * by) / (la * lb)
            c = c if c < 1.0 else 1.0
            theta = acos(c if c > -1.0 else -1.0)
            if chord == 0.0 or theta >= pi:
                values.append(DEGENERATE_CURVATURE)
            else:
                values.append(2.0 * sin(theta) / chord)
        # The next triplet's first edge is this one's second.
        x1, y1, x2, y2, ax, ay, la = x2, y2, x3, y3, bx, by, lb
    return sum(values) / count


def total_acceleration(
    speeds: Sequence[float], points: Sequence[Point], previous_mean_speed: float
) -> tuple[float, float]:
    """(a_total, mean speed) of one 10-sample window."""
    mean_v = sum(speeds) / len(speeds)
    a_t = (mean_v - previous_mean_speed) / (len(speeds) * DT_S)
    a_n = mean_v * mean_v * mean_curvature(points)
    return math.hypot(a_t, a_n), mean_v


def car_box(x: float, y: float, heading_rad: float) -> np.ndarray:
    """The 4 corners (4, 2) of a car's collision rectangle."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    cx, cy = x - BOX_BACK_OFFSET_M * c, y - BOX_BACK_OFFSET_M * s
    hl, hw = CAR_LENGTH_M / 2.0, CAR_WIDTH_M / 2.0
    corners = []
    for lx, ly in ((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)):
        corners.append((cx + lx * c - ly * s, cy + lx * s + ly * c))
    return np.array(corners)


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals (touching counts as contact)."""
    for poly in (a, b):
        for i in range(4):
            ex, ey = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-ey, ex])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def car_corners(x: float, y: float, heading_rad: float) -> tuple[float, ...]:
    """car_box as a flat tuple (x0, y0, ..., x3, y3) of plain floats, for the per-tick check."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    cx, cy = x - BOX_BACK_OFFSET_M * c, y - BOX_BACK_OFFSET_M * s
    hl, hw = CAR_LENGTH_M / 2.0, CAR_WIDTH_M / 2.0
    return (
        cx + hl * c - hw * s,
        cy + hl * s + hw * c,
        cx + hl * c + hw * s,
        cy + hl * s - hw * c,
        cx - hl * c + hw * s,
        cy - hl * s - hw * c,
        cx - hl * c - hw * s,
        cy - hl * s + hw * c,
    )


def apart_across(
    ego_x: float,
    ego_y: float,
    cos_yaw: float,
    sin_yaw: float,
    x: float,
    y: float,
    ux: float,
    uy: float,
) -> bool:
    """A cheap sufficient test that the ego's box (car_corners at its yaw) and a car's box
    (car_corners at (x, y), heading the unit vector (ux, uy)) do not touch: they are apart
    along the ego's lateral axis by more than 1e-6 m, far beyond rounding, so corners_overlap
    finds them apart too (tests/mock_sim/test_monitors.py checks it). It rejects the cars in
    the next lane, most of those that the broad phase lets through."""
    if not 0.99 < ux * ux + uy * uy < 1.01:  # not a unit heading: no claim
        return False
    lateral = abs(cos_yaw * (y - ego_y) - sin_yaw * (x - ego_x))
    sin_d = abs(cos_yaw * uy - sin_yaw * ux)
    cos_d = abs(cos_yaw * ux + sin_yaw * uy)
    # The ego's half width, then the car's half extent across the ego's axis plus how far
    # its box's back offset moves it across.
    hw, hl = CAR_WIDTH_M / 2.0, CAR_LENGTH_M / 2.0
    return lateral > hw * (1.0 + cos_d) + (hl + BOX_BACK_OFFSET_M) * sin_d + 1e-6


@numba.njit(cache=True)
def corners_overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """boxes_overlap on car_corners tuples, in plain float arithmetic, compiled (it runs every
    tick a car is near the ego, 2-7 us in Python).

    Unrolled: per edge i -> i+1 of each box the axis (-ey, ex), the same products and sums as
    a loop over the corners would form, so the same bits (tests/mock_sim/test_monitors.py
    compares it with boxes_overlap and the loop); Python's max and min are spelled out
    (`_max4`, `_min4`: each keeps the first item unless a later one compares greater, or less),
    so NaN gives their answers too."""
    ax0, ay0, ax1, ay1, ax2, ay2, ax3, ay3 = a
    bx0, by0, bx1, by1, bx2, by2, bx3, by3 = b
    axes = (
        (ay0 - ay1, ax1 - ax0),
        (ay1 - ay2, ax2 - ax1),
        (ay2 - ay3, ax3 - ax2),
        (ay3 - ay0, ax0 - ax3),
        (by0 - by1, bx1 - bx0),
        (by1 - by2, bx2 - bx1),
        (by2 - by3, bx3 - bx2),
        (by3 - by0, bx0 - bx3),
    )
    for px, py in axes:
        pa0, pa1 = ax0 * px + ay0 * py, ax1 * px + ay1 * py
        pa2, pa3 = ax2 * px + ay2 * py, ax3 * px + ay3 * py
        pb0, pb1 = bx0 * px + by0 * py, bx1 * px + by1 * py
        pb2, pb3 = bx2 * px + by2 * py, bx3 * px + by3 * py
        if _max4(pa0, pa1, pa2, pa3) < _min4(pb0, pb1, pb2, pb3) or _max4(
            pb0, pb1, pb2, pb3
        ) < _min4(pa0, pa1, pa2, pa3):
            return False
    return True


@register_jitable  # compiled into corners_overlap
def _max4(v0: float, v1: float, v2: float, v3: float) -> float:
    """max(v0, v1, v2, v3) as Python computes it."""
    m = v0
    if v1 > m:
        m = v1
    if v2 > m:
        m = v2
    if v3 > m:
        m = v3
    return m


@register_jitable  # compiled into corners_overlap
def _min4(v0: float, v1: float, v2: float, v3: float) -> float:
    """min(v0, v1, v2, v3) as Python computes it."""
    m = v0
    if v1 < m:
        m = v1
    if v2 < m:
        m = v2
    if v3 < m:
        m = v3
    return m


def cars_collide(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
    """Whether two cars (x, y, heading_rad) touch."""
    return boxes_overlap(car_box(*a), car_box(*b))


def lane_violation(d: float, straddle_ticks: int) -> tuple[bool, int]:
    """(flag, new straddle counter) for one tick at lateral position d."""
    if d < 0.8 or d > 11.2:
        return True, straddle_ticks if (3.2 < d < 4.8 or 7.2 < d < 8.8) else 0
    if 3.2 < d < 4.8 or 7.2 < d < 8.8:
        straddle_ticks += 1
    else:
        straddle_ticks = 0
    return straddle_ticks > STRADDLE_LIMIT_TICKS, straddle_ticks


@dataclass
class IncidentFlags:
    """The flags of one tick (True while raised)."""

    max_accel: bool = False
    max_jerk: bool = False
    speed_limit: bool = False
    out_of_lane: bool = False
    collision: bool = False

    def as_dict(self) -> dict[str, bool]:
        return {
            "max_accel": self.max_accel,
            "max_jerk": self.max_jerk,
            "speed_limit": self.speed_limit,
            "out_of_lane": self.out_of_lane,
            "collision": self.collision,
        }


INCIDENT_NAMES = ("max_accel", "max_jerk", "speed_limit", "out_of_lane", "collision")


@dataclass
class EgoMonitor:
    """Per-tick state of the monitors; `update` takes one tick's ego sample."""

    speeds: list[float] = field(default_factory=list)
    points: list[Point] = field(default_factory=list)
    accel_values: list[float] = field(default_factory=list)
    prev_mean_speed: float = 0.0
    prev_mean_accel: float = 0.0
    straddle_ticks: int = 0
    flags: IncidentFlags = field(default_factory=IncidentFlags)
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(INCIDENT_NAMES, 0))
    max_accel_seen: float = 0.0
    max_jerk_seen: float = 0.0
    last_accel: float = 0.0
    last_jerk: float = 0.0

    def update(self, x: float, y: float, speed_mps: float, d: float, collided: bool) -> None:
        prev = self.flags
        accel_flag, jerk_flag = prev.max_accel, prev.max_jerk
        speeds, points = self.speeds, self.points
        speeds.append(speed_mps)
        points.append((x, y))
        if len(speeds) == ACCEL_WINDOW:
            a_total, self.prev_mean_speed = total_acceleration(speeds, points, self.prev_mean_speed)
            speeds.clear()
            points.clear()
            self.last_accel = a_total
            self.max_accel_seen = max(self.max_accel_seen, a_total)
            accel_flag = a_total >= MAX_ACCEL_MPS2
            self.accel_values.append(a_total)
            if len(self.accel_values) == JERK_WINDOW:
                mean_a = sum(self.accel_values) / JERK_WINDOW
                jerk = (mean_a - self.prev_mean_accel) / (JERK_WINDOW * ACCEL_WINDOW * DT_S)
                self.prev_mean_accel = mean_a
                self.accel_values.clear()
                self.last_jerk = jerk
                self.max_jerk_seen = max(self.max_jerk_seen, abs(jerk))
                jerk_flag = abs(jerk) >= MAX_JERK_MPS3
        # lane_violation, inlined (hot path).
        straddling = 3.2 < d < 4.8 or 7.2 < d < 8.8
        if d < 0.8 or d > 11.2:
            lane_flag = True
            if not straddling:
                self.straddle_ticks = 0
        elif straddling:
            self.straddle_ticks += 1
            lane_flag = self.straddle_ticks > STRADDLE_LIMIT_TICKS
        else:
            if self.straddle_ticks:
                self.straddle_ticks = 0
            lane_flag = False  # 0 > STRADDLE_LIMIT_TICKS
        speed_flag = speed_mps * MPS_TO_MPH > SPEED_LIMIT_MPH
        if not (accel_flag or jerk_flag or speed_flag or lane_flag or collided):
            # Nothing raised (the usual tick): no rising edge; flags drop if any were up.
            p = prev
            if p.max_accel or p.max_jerk or p.speed_limit or p.out_of_lane or p.collision:
                self.flags = IncidentFlags()
            return
        counts = self.counts
        # Rising edges only: a flag held for many ticks is one incident.
        if accel_flag and not prev.max_accel:
            counts["max_accel"] += 1
        if jerk_flag and not prev.max_jerk:
            counts["max_jerk"] += 1
        if speed_flag and not prev.speed_limit:
            counts["speed_limit"] += 1
        if lane_flag and not prev.out_of_lane:
            counts["out_of_lane"] += 1
        if collided and not prev.collision:
            counts["collision"] += 1
        if (
            accel_flag != prev.max_accel
            or jerk_flag != prev.max_jerk
            or speed_flag != prev.speed_limit
            or lane_flag != prev.out_of_lane
            or collided != prev.collision
        ):
            self.flags = IncidentFlags(accel_flag, jerk_flag, speed_flag, lane_flag, collided)


def monitor_path(
    points: Sequence[Point],
    d_values: Sequence[float] | None = None,
    collisions: Sequence[bool] | None = None,
) -> EgoMonitor:
    """Run the monitors over a driven path sampled every 0.02 s (speed = last step / dt; the
    first sample has speed 0, as a car starting at rest). Returns the final monitor state."""
    mon = EgoMonitor()
    prev = points[0]
    for i, p in enumerate(points):
        v = math.hypot(p[0] - prev[0], p[1] - prev[1]) / DT_S
        d = 6.0 if d_values is None else d_values[i]
        hit = False if collisions is None else collisions[i]
        mon.update(p[0], p[1], v, d, hit)
        prev = p
    return mon
