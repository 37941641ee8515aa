"""The tick's plain-Python fast paths give the same bits as the forms they replaced.

- frenet.closest_and_frenet against closest_waypoint_near then frenet_from_waypoint;
- mean_curvature (its clamp without min/max) against the triplet_curvature reference;
- EgoMonitor.update against the earlier update, kept here as the reference;
- the world's collision check skipped when the plan has no candidate car: every tick the full
  check (World._colliding_car) agrees with what the tick recorded.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import frenet, monitors
from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper
from mock_sim.monitors import (
    ACCEL_WINDOW,
    JERK_WINDOW,
    MAX_ACCEL_MPS2,
    MAX_JERK_MPS3,
    MPS_TO_MPH,
    SPEED_LIMIT_MPH,
    STRADDLE_LIMIT_TICKS,
    EgoMonitor,
    IncidentFlags,
    total_acceleration,
    triplet_curvature,
)
from mock_sim.track import Track, load_track
from tests.conftest import REAL_MAP_PATH

TRACKS: list[Track] = [load_track(None)]
if REAL_MAP_PATH.is_file():
    TRACKS.append(load_track(REAL_MAP_PATH))


def _bits(value: float) -> bytes:
    return struct.pack("d", value)


def _outcome(fn: Callable[[], float]) -> object:
    """The bits of fn's result, or the type of what it raised (an underflow to a zero
    product divides by zero in both forms)."""
    try:
        return _bits(fn())
    except ArithmeticError as exc:
        return type(exc)


# -- the ego's Frenet ----------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(range(len(TRACKS))),
    st.integers(min_value=0, max_value=10_000),
    st.floats(min_value=-40.0, max_value=40.0),
    st.floats(min_value=-40.0, max_value=40.0),
    st.integers(min_value=-2, max_value=2),
)
def test_closest_and_frenet_matches_the_two_calls(
    which: int, wp: int, dx: float, dy: float, hint_shift: int
) -> None:
    track = TRACKS[which]
    wp %= track.n
    x, y = track.xl[wp] + dx, track.yl[wp] + dy
    hint = (frenet.closest_waypoint(track, x, y) + hint_shift) % track.n
    want_wp = frenet.closest_waypoint_near(track, x, y, hint)
    want_s, want_d = frenet.frenet_from_waypoint(track, x, y, want_wp)
    got_wp, got_s, got_d = frenet.closest_and_frenet(track, x, y, hint)
    assert got_wp == want_wp
    assert _bits(got_s) == _bits(want_s)
    assert _bits(got_d) == _bits(want_d)


def test_closest_and_frenet_on_waypoints_exactly() -> None:
    # On a waypoint (the projection's ends, d = 0 and its sign test on a tie).
    for track in TRACKS:
        for wp in range(0, track.n, 7):
            x, y = track.xl[wp], track.yl[wp]
            want_s, want_d = frenet.frenet_from_waypoint(track, x, y, wp)
            got = frenet.closest_and_frenet(track, x, y, wp)
            assert got[0] == wp
            assert (_bits(got[1]), _bits(got[2])) == (_bits(want_s), _bits(want_d))


# -- mean_curvature ------------------------------------------------------------------------

_coord = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from(
    [0.0, -0.0, 1.0, -1.0, 1e-300, 1e300]
)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(_coord, _coord), min_size=3, max_size=10), st.data())
def test_mean_curvature_matches_triplets_on_any_floats(
    points: list[tuple[float, float]], data: st.DataObject
) -> None:
    # Repeats and reversals (the degenerate triplets) as well as arbitrary floats.
    for _ in range(data.draw(st.integers(min_value=0, max_value=3))):
        i = data.draw(st.integers(min_value=1, max_value=len(points) - 1))
        points[i] = points[data.draw(st.integers(min_value=0, max_value=i - 1))]

    def reference() -> float:
        triplets = range(len(points) - 2)
        values = [triplet_curvature(points[i], points[i + 1], points[i + 2]) for i in triplets]
        return sum(values) / (len(points) - 2)

    assert _outcome(lambda: monitors.mean_curvature(points)) == _outcome(reference)


# -- EgoMonitor.update ---------------------------------------------------------------------


class _ReferenceMonitor(EgoMonitor):
    """EgoMonitor with the update of main at 0ed7e3c (before this change)."""

    def update(self, x: float, y: float, speed_mps: float, d: float, collided: bool) -> None:
        prev = self.flags
        accel_flag, jerk_flag = prev.max_accel, prev.max_jerk
        self.speeds.append(speed_mps)
        self.points.append((x, y))
        if len(self.speeds) == ACCEL_WINDOW:
            a_total, self.prev_mean_speed = total_acceleration(
                self.speeds, self.points, self.prev_mean_speed
            )
            self.speeds.clear()
            self.points.clear()
            self.last_accel = a_total
            self.max_accel_seen = max(self.max_accel_seen, a_total)
            accel_flag = a_total >= MAX_ACCEL_MPS2
            self.accel_values.append(a_total)
            if len(self.accel_values) == JERK_WINDOW:
                mean_a = sum(self.accel_values) / JERK_WINDOW
                jerk = (mean_a - self.prev_mean_accel) / (JERK_WINDOW * ACCEL_WINDOW * 0.02)
                self.prev_mean_accel = mean_a
                self.accel_values.clear()
                self.last_jerk = jerk
                self.max_jerk_seen = max(self.max_jerk_seen, abs(jerk))
                jerk_flag = abs(jerk) >= MAX_JERK_MPS3
        straddling = 3.2 < d < 4.8 or 7.2 < d < 8.8
        if d < 0.8 or d > 11.2:
            lane_flag = True
            if not straddling:
                self.straddle_ticks = 0
        else:
            self.straddle_ticks = self.straddle_ticks + 1 if straddling else 0
            lane_flag = self.straddle_ticks > STRADDLE_LIMIT_TICKS
        speed_flag = speed_mps * MPS_TO_MPH > SPEED_LIMIT_MPH
        if not (accel_flag or jerk_flag or speed_flag or lane_flag or collided):
            p = prev
            if p.max_accel or p.max_jerk or p.speed_limit or p.out_of_lane or p.collision:
                self.flags = IncidentFlags()
            return
        counts = self.counts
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


def _monitor_state(m: EgoMonitor) -> tuple[object, ...]:
    floats = (m.prev_mean_speed, m.prev_mean_accel, m.max_accel_seen, m.max_jerk_seen)
    floats += (m.last_accel, m.last_jerk)
    return (
        [_bits(v) for v in floats],
        [_bits(v) for v in m.speeds],
        [(_bits(a), _bits(b)) for a, b in m.points],
        [_bits(v) for v in m.accel_values],
        m.straddle_ticks,
        type(m.straddle_ticks),
        m.flags.as_dict(),
        dict(m.counts),
    )


def _update_outcome(m: EgoMonitor, sample: tuple[float, float, float, float], hit: bool) -> object:
    """None, or the type of what m.update raised."""
    try:
        m.update(*sample, hit)
    except ArithmeticError as exc:
        return type(exc)
    return None


# d near every band edge, speeds near the limit (22.35 m/s) and big steps (accel, jerk).
_d = st.sampled_from([0.79, 0.8, 2.0, 3.2, 3.21, 4.0, 4.8, 6.0, 7.2, 7.5, 8.8, 11.2, 11.3, -1.0])
_d_runs = st.tuples(_d, st.integers(min_value=1, max_value=200))
_speed = st.floats(min_value=0.0, max_value=40.0) | st.sampled_from([22.352, 0.0, math.nan])


@settings(max_examples=150, deadline=None)
@given(
    st.lists(_d_runs, min_size=1, max_size=6),
    st.lists(_speed, min_size=1, max_size=30),
    st.lists(st.booleans(), min_size=1, max_size=20),
    st.floats(min_value=-5.0, max_value=5.0),
)
def test_monitor_update_matches_the_earlier_update(
    d_runs: list[tuple[float, int]], speeds: list[float], hits: list[bool], curl: float
) -> None:
    new, ref = EgoMonitor(), _ReferenceMonitor()
    ds = [d for d, n in d_runs for _ in range(n)]
    x = y = 0.0
    for i, d in enumerate(ds):
        v = speeds[i % len(speeds)]
        v = 0.0 if v != v else v  # a NaN speed would make NaN positions; keep it as 0
        x += v * 0.02
        y += curl * 0.001 * (i % 17)
        hit = hits[i % len(hits)]
        raised = [_update_outcome(m, (x, y, v, d), hit) for m in (new, ref)]
        assert raised[0] == raised[1], i
        assert _monitor_state(new) == _monitor_state(ref), i
        if raised[0] is ZeroDivisionError:
            break  # both stopped at the same point; their states after it are not compared


# -- the collision check's fast path -------------------------------------------------------


@pytest.mark.parametrize(
    ("profile", "n_cars", "start", "seed", "ticks", "skips"),
    [
        ("udacity", 12, "scattered", 0, 2000, True),
        ("dense", None, "scattered", 1, 2000, True),
        ("dense", None, "parked", 2, 2000, True),
        ("udacity", 200, "scattered", 0, 300, False),  # always a car near: nothing skipped
    ],
)
def test_skipped_collision_checks_agree_with_the_full_check(
    profile: str,
    n_cars: int | None,
    start: str,
    seed: int,
    ticks: int,
    skips: bool,
    real_map_path: Path,
) -> None:
    sim = MockSim(real_map_path, profile, seed, n_cars=n_cars, start=start)
    world = sim.world
    keeper = LaneKeeper(sim.track)
    skipped = 0

    def check(w: object) -> None:
        nonlocal skipped
        tr = world.traffic
        ref = tr.candidates_ref
        assert ref is not None  # every tick asks at least once per plan
        if not tr.candidate_list:
            skipped += 1
        # The full check (it recomputes nothing here: the ego has not moved since the tick).
        got = world._colliding_car()
        assert tr.candidates_ref is ref
        if world.monitor.flags.collision:
            assert got is not None and got == world.last_collider
        else:
            assert got is None

    consumed = 0
    while sim.ticks < ticks:
        sim.apply_control(*keeper.points(consumed))
        sim.advance(5, check)
        consumed += 5
    assert (skipped > 0) == skips
