"""Track: Frenet round trips, the s wrap, map errors, the map-fit check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.errors import MapError, MapMismatchError
from planner.track import Track


def _round_trip_error(track: Track, s: float, d: float) -> float:
    x, y = track.to_xy(s, d)
    s2, d2 = track.to_frenet(x, y)
    x2, y2 = track.to_xy(s2, d2)
    return float(np.hypot(x2 - x, y2 - y)[0])


@settings(max_examples=300, deadline=None)
@given(u=st.floats(0.0, 1.0), d=st.floats(-12.0, 12.0))
def test_round_trip_within_1cm_generated(generated_track: Track, u: float, d: float) -> None:
    assert _round_trip_error(generated_track, u * generated_track.max_s, d) < 0.01


@settings(max_examples=300, deadline=None)
@given(u=st.floats(0.0, 1.0), d=st.floats(-12.0, 12.0))
def test_round_trip_within_1cm_real(real_track: Track, u: float, d: float) -> None:
    assert _round_trip_error(real_track, u * real_track.max_s, d) < 0.01


@settings(max_examples=200, deadline=None)
@given(
    u=st.floats(0.0, 1.0),
    d=st.floats(-12.0, 12.0),
    guess_err=st.floats(-5.0, 5.0),
    glitch=st.booleans(),
)
def test_cartesian_round_trip_with_guess(
    real_track: Track, u: float, d: float, guess_err: float, glitch: bool
) -> None:
    """Cartesian -> Frenet -> Cartesian with a rough (or glitched s=0) starting guess."""
    s = u * real_track.max_s
    x, y = real_track.to_xy(s, d)
    guess = 0.0 if glitch else s + guess_err
    s2, d2 = real_track.to_frenet(x, y, [guess])
    x2, y2 = real_track.to_xy(s2, d2)
    assert float(np.hypot(x2 - x, y2 - y)[0]) < 0.01
    assert abs(float(d2[0]) - d) < 0.01


def test_real_map_length_and_start(real_track: Track) -> None:
    assert real_track.max_s == pytest.approx(6945.554, abs=0.01)
    s, d = real_track.to_frenet(909.48, 1128.67)  # the observed ego start (PROTOCOL.md §9)
    assert s[0] == pytest.approx(124.8336, abs=1.0)  # the simulator's s, to a metre
    assert d[0] == pytest.approx(6.164833, abs=0.3)


def test_wrap_is_continuous(real_track: Track) -> None:
    eps = 1e-3
    xa, ya = real_track.to_xy(real_track.max_s - eps, 6.0)
    xb, yb = real_track.to_xy(eps, 6.0)
    assert float(np.hypot(xa - xb, ya - yb)[0]) < 0.01
    x, y = real_track.to_xy(np.array([-0.5, 0.5, real_track.max_s + 0.5]), 6.0)
    s, _ = real_track.to_frenet(x, y)
    assert s[0] == pytest.approx(real_track.max_s - 0.5, abs=1e-6)
    assert s[1] == pytest.approx(0.5, abs=1e-6)
    assert s[2] == pytest.approx(0.5, abs=1e-6)
    assert real_track.wrap_gap(real_track.max_s - 10.0) == pytest.approx(-10.0)


def test_centre_line_stays_near_the_simulators_polyline(real_track: Track) -> None:
    """Lanes must fit the simulator's lane monitors, which measure d against the polyline."""
    pts = real_track.waypoints_xy
    closed = np.vstack([pts, pts[:1]])
    # Distance of every waypoint from our centre line: small (the polyline's corners).
    _, d = real_track.to_frenet(closed[:, 0], closed[:, 1])
    assert np.abs(d).max() < 1.0


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("1 2 3 4\n", "5 numbers"),
        ("a b c d e\n", "5 numeric columns"),
        ("0 0 0 0 1\n1 0 1 0 1\n2 0 2 0 1\n", "at least 4"),
        ("0 0 0 0 1\n1 0 1 0 1\n2 0 2 0 1\nnan 0 3 0 1\n", "NaN"),
        ("0 0 0 0 1\n0 0 0 0 1\n2 0 2 0 1\n2 2 3 0 1\n", "coincide"),
    ],
)
def test_bad_map_files_raise_one_line(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "map.csv"
    path.write_text(text)
    with pytest.raises(MapError, match=fragment) as info:
        Track.from_csv(path)
    assert "\n" not in str(info.value)


def test_missing_map_names_the_option(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="--map"):
        Track.from_csv(tmp_path / "nope.csv")


def test_check_fits(real_track: Track, generated_track: Track) -> None:
    real_track.check_fits(909.48, 1128.67, 124.8336, 6.164833)
    with pytest.raises(MapMismatchError, match="--map"):
        generated_track.check_fits(909.48, 1128.67, 124.8336, 6.164833)


@pytest.mark.parametrize("threads", [2, 4])
def test_a_track_is_the_same_whatever_the_blas_thread_count(
    real_map_path: Path, threads: int
) -> None:
    """Round seven: the least-squares fit's low bits depended on the BLAS thread count, so a
    Ray worker (one thread) and a 2-core process built different tracks (1 evaluation lap in
    100 differed in its 11th digit). The fit now runs on one thread whatever the caller set."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        one = Track.from_csv(real_map_path)
    with threadpool_limits(limits=threads, user_api="blas"):
        many = Track.from_csv(real_map_path)
    assert one._poly.tobytes() == many._poly.tobytes()
    assert one._rows.tobytes() == many._rows.tobytes()
