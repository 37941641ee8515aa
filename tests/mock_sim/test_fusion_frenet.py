"""The hinted, remembering sensor-fusion Frenet against the reference, frenet.frenet_many.

NearestWaypoints.closest must give frenet.closest_waypoint's index for any point from any
hint; CarFrenet.frenet, cast to float32, must give frenet_many(track, x, y, x, y) bit for bit,
whatever sequence of positions the cars go through (still, moving a little, teleported, NaN,
infinite, huge), on both maps.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import frenet
from mock_sim.direct_telemetry import nearest_waypoints
from mock_sim.fusion_frenet import CarFrenet
from mock_sim.track import Track, load_track
from tests.conftest import REAL_MAP_PATH

TRACKS: list[Track] = [load_track(None)]
if REAL_MAP_PATH.is_file():
    TRACKS.append(load_track(REAL_MAP_PATH))

coordinate = st.one_of(
    st.floats(-500.0, 3000.0),  # around both maps
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 1e155, 1e-300, math.nan, math.inf]),
)


def _on_road(track: Track, rng: np.random.Generator) -> tuple[float, float]:
    """A point near the road: a waypoint shifted along the segment and across the lanes."""
    i = int(rng.integers(track.n))
    j = (i + 1) % track.n
    f, lat = float(rng.random()), float(rng.uniform(-2.0, 14.0))
    x = track.x[i] + f * (track.x[j] - track.x[i]) + lat * track.nx[i]
    y = track.y[i] + f * (track.y[j] - track.y[i]) + lat * track.ny[i]
    return float(x), float(y)


@settings(max_examples=200, deadline=None)
@given(
    track_i=st.integers(0, len(TRACKS) - 1),
    x=coordinate,
    y=coordinate,
    hint=st.integers(0, 10**6),
    seed=st.integers(0, 10**6),
    near_road=st.booleans(),
)
def test_closest_equals_the_full_argmin_from_any_hint(
    track_i: int, x: float, y: float, hint: int, seed: int, near_road: bool
) -> None:
    track = TRACKS[track_i]
    if near_road:
        x, y = _on_road(track, np.random.default_rng(seed))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow in the reference
        expected = frenet.closest_waypoint(track, x, y)
        assert nearest_waypoints(track).closest(x, y, hint % track.n) == expected


def test_closest_on_waypoints_and_midpoints_ties_included() -> None:
    """Exactly on a waypoint, and halfway between two (equal distances: the lower index)."""
    for track in TRACKS:
        near = nearest_waypoints(track)
        for i in range(track.n):
            j = (i + 1) % track.n
            mx, my = (track.xl[i] + track.xl[j]) / 2.0, (track.yl[i] + track.yl[j]) / 2.0
            for px, py in ((track.xl[i], track.yl[i]), (mx, my)):
                expected = frenet.closest_waypoint(track, px, py)
                for hint in (i, j, (i + track.n // 2) % track.n):
                    assert near.closest(px, py, hint) == expected


def _assert_same(track: Track, cars: CarFrenet, xs: list[float], ys: list[float]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # NaN/inf arithmetic, float32 overflow
        ax, ay = np.array(xs), np.array(ys)
        ref_s, ref_d = frenet.frenet_many(track, ax, ay, ax, ay)
        s, d = cars.frenet(xs, ys)
        got_s, got_d = np.array(s).astype(np.float32), np.array(d).astype(np.float32)
    assert got_s.tobytes() == ref_s.tobytes(), (xs, ys, got_s, ref_s)
    assert got_d.tobytes() == ref_d.tobytes(), (xs, ys, got_d, ref_d)


@settings(max_examples=80, deadline=None)
@given(
    track_i=st.integers(0, len(TRACKS) - 1),
    n_cars=st.integers(1, 14),
    seed=st.integers(0, 10**6),
    moves=st.lists(
        st.tuples(
            st.sampled_from(["still", "step", "x_only", "y_only", "jump", "odd"]),
            coordinate,
            coordinate,
        ),
        min_size=1,
        max_size=12,
    ),
)
def test_car_frenet_equals_frenet_many_over_sequences(
    track_i: int, n_cars: int, seed: int, moves: list[tuple[str, float, float]]
) -> None:
    """Frames of positions: all still (the memo answers), moved a little along the road (the
    hints answer; one coordinate only, too), teleported anywhere on the road, or set to
    arbitrary numbers."""
    track = TRACKS[track_i]
    rng = np.random.default_rng(seed)
    cars = CarFrenet(track, nearest_waypoints(track), n_cars)
    points = [_on_road(track, rng) for _ in range(n_cars)]
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    _assert_same(track, cars, xs, ys)
    for kind, ax, ay in moves:
        for k in range(n_cars):
            pick = int(rng.integers(4))
            if kind == "step" and pick:
                xs[k] += float(rng.uniform(-1.0, 1.0))
                ys[k] += float(rng.uniform(-1.0, 1.0))
            elif kind == "x_only" and pick:  # the memo must key on both coordinates
                xs[k] += float(rng.uniform(-1.0, 1.0))
            elif kind == "y_only" and pick:
                ys[k] += float(rng.uniform(-1.0, 1.0))
            elif kind == "jump" and pick:
                xs[k], ys[k] = _on_road(track, rng)
            elif kind == "odd" and pick == 1:
                xs[k], ys[k] = ax, ay
        _assert_same(track, cars, list(xs), list(ys))
