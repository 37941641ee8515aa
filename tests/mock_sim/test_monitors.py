"""Incident monitors (PROTOCOL.md §7) on hand-computed paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import monitors
from mock_sim.monitors import (
    boxes_overlap,
    car_box,
    car_corners,
    cars_collide,
    corners_overlap,
    monitor_path,
    triplet_curvature,
)

DT = 0.02


def accelerating(a_mps2: float, ticks: int = 300) -> list[tuple[float, float]]:
    return [(0.5 * a_mps2 * (i * DT) ** 2, 0.0) for i in range(ticks)]


def test_straight_acceleration_at_12_flags() -> None:
    mon = monitor_path(accelerating(12.0))
    assert mon.counts["max_accel"] == 1  # one event, held while it lasts
    assert mon.max_accel_seen == pytest.approx(12.0, rel=1e-6)


def test_straight_acceleration_at_8_does_not_flag() -> None:
    mon = monitor_path(accelerating(8.0))
    assert mon.counts["max_accel"] == 0
    assert mon.max_accel_seen == pytest.approx(8.0, rel=1e-6)


def test_jerk_of_the_one_second_means() -> None:
    # From rest at 12 m/s^2: acceleration samples 6.6, 12, 12, 12, 12 -> mean 10.92 after 1 s.
    assert monitor_path(accelerating(12.0)).counts["max_jerk"] == 1
    assert monitor_path(accelerating(8.0)).counts["max_jerk"] == 0


def test_circle_normal_acceleration() -> None:
    # 20 m/s on a 30 m radius: v^2/r = 13.3 m/s^2 (flag); on 50 m: 8 m/s^2 (no flag).
    for radius, flagged in ((30.0, 1), (50.0, 0)):
        w = 20.0 / radius
        pts = [
            (radius * math.sin(w * i * DT), radius * (1 - math.cos(w * i * DT))) for i in range(200)
        ]
        mon = monitors.EgoMonitor()
        for i, p in enumerate(pts):
            mon.update(p[0], p[1], 0.0 if i == 0 else 20.0, 6.0, False)
        # The first window also sees the 0 -> 20 m/s step; count flags after it.
        assert mon.counts["max_accel"] >= flagged
        assert (mon.last_accel >= 10.0) == bool(flagged)


def test_degenerate_triplets() -> None:
    assert triplet_curvature((0, 0), (0, 0), (1, 0)) == 0.0  # zero-length step adds 0
    assert triplet_curvature((0, 0), (1, 0), (0, 0)) == monitors.DEGENERATE_CURVATURE


def test_speed_over_50_mph_for_one_step_flags() -> None:
    limit_step = 50.0 / monitors.MPS_TO_MPH * DT  # 0.44704 m
    slow = [(i * 0.44, 0.0) for i in range(20)]
    assert monitor_path(slow).counts["speed_limit"] == 0
    one_fast = [*slow, (slow[-1][0] + limit_step + 0.001, 0.0)]
    assert monitor_path(one_fast).counts["speed_limit"] == 1


def _lane_run(straddle_ticks: int) -> monitors.EgoMonitor:
    ds = [6.0] * 10 + [4.0] * straddle_ticks + [6.0] * 10
    pts = [(i * 0.4, 0.0) for i in range(len(ds))]
    return monitor_path(pts, d_values=ds)


def test_150_step_straddle_does_not_flag_151_does() -> None:
    assert _lane_run(150).counts["out_of_lane"] == 0
    assert _lane_run(151).counts["out_of_lane"] == 1


def test_outside_the_road_flags_at_once() -> None:
    for d in (0.79, 11.21, -3.0):
        assert monitors.lane_violation(d, 0)[0]
    for d in (0.8, 11.2, 6.0):
        assert not monitors.lane_violation(d, 0)[0]


def test_collision_boxes() -> None:
    ego = (100.0, 50.0, 0.0)
    assert cars_collide(ego, (104.4, 50.0, 0.0))  # 4.4 m apart, 4.47 m long: touching
    assert not cars_collide(ego, (104.5, 50.0, 0.0))
    assert cars_collide(ego, (100.0, 52.4, 0.0))  # 2.4 m apart, 2.43 m wide
    assert not cars_collide(ego, (100.0, 52.5, 0.0))
    # Rotated 90 degrees: its long side now spans y, its half width 1.215 along x.
    assert cars_collide(ego, (100.0 + 2.235 - 0.157 + 1.2, 50.0, math.pi / 2))
    assert not cars_collide(ego, (100.0 + 2.235 - 0.157 + 1.3, 50.0 + 0.157, math.pi / 2))


def test_incidents_count_rising_edges() -> None:
    mon = monitors.EgoMonitor()
    hits = [False, True, True, True, False, True, False]
    for i, hit in enumerate(hits):
        mon.update(i * 0.4, 0.0, 20.0, 6.0, hit)
    assert mon.counts["collision"] == 2


def test_mean_curvature_matches_triplet_reference_bit_for_bit() -> None:
    # mean_curvature inlines triplet_curvature for speed; it must give the same bits,
    # degenerate windows (repeated points, reversals) included.
    rng = np.random.default_rng(3)
    for trial in range(300):
        pts = [(float(x), float(y)) for x, y in rng.normal(0.0, 3.0, size=(10, 2))]
        if trial % 3 == 0:
            pts[4] = pts[3]  # a zero-length step
        if trial % 5 == 0:
            pts[7] = pts[5]  # a reversal: chord 0
        if trial % 7 == 0:
            pts = [(float(round(x)), 0.0) for x, _ in pts]  # collinear, some theta = pi
        ref = sum(triplet_curvature(pts[i], pts[i + 1], pts[i + 2]) for i in range(8)) / 8
        assert monitors.mean_curvature(pts) == ref


def _corners_overlap_loop(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """The straightforward loop form of corners_overlap (the unrolled one must equal it)."""
    for poly in (a, b):
        for i in range(0, 8, 2):
            j = (i + 2) % 8
            px, py = poly[i + 1] - poly[j + 1], poly[j] - poly[i]
            pa = [a[k] * px + a[k + 1] * py for k in (0, 2, 4, 6)]
            pb = [b[k] * px + b[k + 1] * py for k in (0, 2, 4, 6)]
            if max(pa) < min(pb) or max(pb) < min(pa):
                return False
    return True


@settings(max_examples=400, deadline=None)
@given(
    x=st.floats(-6.0, 6.0),
    y=st.floats(-4.0, 4.0),
    h1=st.floats(-4.0, 4.0),
    h2=st.floats(-4.0, 4.0),
    snap=st.booleans(),
)
def test_unrolled_corners_overlap_equals_the_loop_and_boxes_overlap(
    x: float, y: float, h1: float, h2: float, snap: bool
) -> None:
    if snap:  # touching boxes: axis-aligned, exactly a car length or width apart
        x, y, h1, h2 = round(x / 4.47) * 4.47, round(y / 2.43) * 2.43, 0.0, 0.0
    a = car_corners(1000.0, 2000.0, h1)
    b = car_corners(1000.0 + x, 2000.0 + y, h2)
    fast = corners_overlap(a, b)
    assert fast == _corners_overlap_loop(a, b)
    assert fast == boxes_overlap(car_box(1000.0, 2000.0, h1), car_box(1000.0 + x, 2000.0 + y, h2))


_corner = st.one_of(
    st.floats(-10.0, 10.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1.0, -1.0]),
)


@settings(max_examples=400, deadline=None)
@given(a=st.tuples(*[_corner] * 8), b=st.tuples(*[_corner] * 8))
def test_compiled_corners_overlap_matches_its_source_on_any_corners(
    a: tuple[float, ...], b: tuple[float, ...]
) -> None:
    # NaN and infinities included: the spelled-out max and min keep Python's answers.
    assert corners_overlap(a, b) == corners_overlap.py_func(a, b)
    assert corners_overlap(a, b) == _corners_overlap_loop(a, b)


@settings(max_examples=600, deadline=None)
@given(
    x=st.floats(-6.0, 6.0),
    y=st.floats(-6.0, 6.0),
    yaw=st.floats(-4.0, 4.0),
    heading=st.floats(-4.0, 4.0),
    graze=st.floats(-1e-5, 1e-5),
)
def test_apart_across_only_where_the_boxes_do_not_touch(
    x: float, y: float, yaw: float, heading: float, graze: float
) -> None:
    # World._colliding_car skips corners_overlap where apart_across holds: it must never
    # hold for touching boxes. Half the cases put the car at the edge of the test's reach
    # (graze m beyond it), where a wrong bound would show.
    ego_x, ego_y = 1000.0, 2000.0
    c, s = math.cos(yaw), math.sin(yaw)
    ux, uy = math.cos(heading), math.sin(heading)
    if graze > 0.0:  # move the car across the ego's axis to just past the bound
        sin_d, cos_d = abs(c * uy - s * ux), abs(c * ux + s * uy)
        reach = 1.215 * (1.0 + cos_d) + (2.235 + 0.157) * sin_d + graze
        along = c * x + s * y
        x, y = along * c - reach * s, along * s + reach * c
    apart = monitors.apart_across(ego_x, ego_y, c, s, ego_x + x, ego_y + y, ux, uy)
    boxes = car_corners(ego_x, ego_y, yaw), car_corners(ego_x + x, ego_y + y, heading)
    if apart:
        assert not corners_overlap(*boxes)


def test_apart_across_rejects_the_next_lane_and_not_a_zero_heading() -> None:
    # A car 4 m to the side, parallel: apart; at 2.4 m (boxes 2.43 m wide touch): not claimed.
    assert monitors.apart_across(0.0, 0.0, 1.0, 0.0, 1.0, 4.0, 1.0, 0.0)
    assert not monitors.apart_across(0.0, 0.0, 1.0, 0.0, 1.0, 2.4, 1.0, 0.0)
    assert not monitors.apart_across(0.0, 0.0, 1.0, 0.0, 1.0, 4.0, 0.0, 0.0)
