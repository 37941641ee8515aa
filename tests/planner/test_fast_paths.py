"""The planner's fast paths give the same bits as the straightforward forms they replaced.

Each reference below is the earlier, plain implementation (kept here, not in the product):
the (n, 2) spline maths of Track, the car-by-car safety margins, the polynomial of a
finished lane change (numpy's linspace grid: tests/planner/test_compiled_keep.py). Equality
is exact (bytes), not approximate: the lap fingerprint (scripts/lap_fingerprint.py) relies
on it.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.lateral import LateralPlan
from planner.manoeuvre import (
    FOLLOWER_BRAKE_MPS2,
    FOLLOWER_REACTION_S,
    FOLLOWER_SEES_M,
    LATERAL_CONFLICT_M,
    assess,
    follower_offsets_m,
    follower_speeds_mps,
)
from planner.safety import EgoPrediction, lateral_destination_m
from planner.scene import SceneCar, lane_of
from planner.track import Track


def _reference_xy(track: Track, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q, t = track._local(s)
    p = ((q[:, 3] * t + q[:, 2]) * t + q[:, 1]) * t + q[:, 0]
    tan = (3.0 * q[:, 3] * t + 2.0 * q[:, 2]) * t + q[:, 1]
    norm = np.hypot(tan[:, 0], tan[:, 1])
    return p[:, 0] + d * tan[:, 1] / norm, p[:, 1] - d * tan[:, 0] / norm


def _reference_frenet(
    track: Track, p: np.ndarray, s: np.ndarray, iterations: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h = track.knot_spacing_m
    for _ in range(iterations):
        q, t = track._local(s)
        r = ((q[:, 3] * t + q[:, 2]) * t + q[:, 1]) * t + q[:, 0] - p
        c1 = ((3.0 * q[:, 3] * t + 2.0 * q[:, 2]) * t + q[:, 1]) / h
        c2 = (6.0 * q[:, 3] * t + 2.0 * q[:, 2]) / (h * h)
        f = (r * c1).sum(axis=1)
        fp = (c1 * c1).sum(axis=1) + (r * c2).sum(axis=1)
        step = f / np.where(fp > 0.1, fp, 0.1)
        s = s - np.clip(step, -h, h)
    q, t = track._local(s)
    c = ((q[:, 3] * t + q[:, 2]) * t + q[:, 1]) * t + q[:, 0]
    tan = (3.0 * q[:, 3] * t + 2.0 * q[:, 2]) * t + q[:, 1]
    norm = np.hypot(tan[:, 0], tan[:, 1])
    r = p - c
    d = (r[:, 0] * tan[:, 1] - r[:, 1] * tan[:, 0]) / norm
    along = np.abs(r[:, 0] * tan[:, 0] + r[:, 1] * tan[:, 1]) / norm
    ok = (along < 1e-5) & (np.abs(d) < 60.0)
    return np.mod(s, track.max_s), d, ok


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 60))
def test_track_fast_paths_match_the_reference(generated_track: Track, seed: int, n: int) -> None:
    track = generated_track
    rng = np.random.default_rng(seed)
    s = rng.uniform(-50.0, track.max_s + 50.0, n)
    d = rng.uniform(-2.0, 14.0, n)
    x, y = track.to_xy(s, d)
    rx, ry = _reference_xy(track, s, d)
    assert x.tobytes() == rx.tobytes() and y.tobytes() == ry.tobytes()
    guess = s + rng.normal(0.0, 3.0, n)
    got = track._project_checked(x, y, guess, iterations=2)
    want = _reference_frenet(track, np.stack([x, y], axis=1), guess, iterations=2)
    for a, b in zip(got, want, strict=True):
        assert a.tobytes() == b.tobytes()
    for ds in rng.uniform(-2.0 * track.max_s, 2.0 * track.max_s, 4).tolist():
        assert track.wrap_gap_m(ds) == float(track.wrap_gap(np.array([ds]))[0])


def test_to_frenet_lists_equals_to_frenet(generated_track: Track) -> None:
    track = generated_track
    for n in (1, 64, 65):
        s = np.linspace(10.0, 900.0, n)
        x, y = track.to_xy(s, np.full(n, 6.0))
        got_s, got_d = track.to_frenet(x, y, s + 1.0)
        assert np.allclose(got_s, s, atol=1e-6) and np.allclose(got_d, 6.0, atol=1e-6)
        list_s, list_d = track.to_frenet_lists(x.tolist(), y.tolist(), (s + 1.0).tolist())
        assert list_s == got_s.tolist() and list_d == got_d.tolist()


def _reference_margins(
    ego: EgoPrediction,
    ego_v: np.ndarray,
    car: SceneCar,
    rate: float,
    uncertain: bool,
    threshold_m: float,
    followers_only: bool,
    contact_only: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The car-by-car margins the matrix form replaced."""
    t = ego.times_s
    behind0 = car.gap_m < 0.0
    pos = follower_offsets_m(car.speed_mps, t, uncertain and behind0)
    v_car = follower_speeds_mps(car.speed_mps, t, uncertain and behind0)
    along = car.gap_m + pos - ego.ds_m
    dest = lateral_destination_m(car.d_m, rate)
    car_d = np.clip(car.d_m + rate * t, min(car.d_m, dest), max(car.d_m, dest))
    across = np.abs(car_d - ego.d_m)
    dist = np.hypot(along, across)
    behind = along < 0.0
    conflict = behind & (across < LATERAL_CONFLICT_M)
    closing = np.maximum(v_car - ego_v, 0.0)
    extra = closing * closing / (2.0 * FOLLOWER_BRAKE_MPS2)
    required = threshold_m + np.where(conflict, extra, 0.0)
    margin = dist - required
    sees = behind & (across < FOLLOWER_SEES_M)
    react = round(FOLLOWER_REACTION_S / max(float(t[1] - t[0]), 1e-3)) if len(t) > 1 else 0
    run = 0
    for k, flag in enumerate(sees.tolist()):
        run = run + 1 if flag else 0
        if run > react:
            margin[k:] = np.where(behind[k:], np.inf, margin[k:])
            break
    if followers_only:
        margin = np.where(behind, margin, np.inf)
    if contact_only:
        margin = np.where(across < LATERAL_CONFLICT_M, margin, np.inf)
    return margin, dist, required


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31), n_cars=st.integers(1, 12), braking=st.booleans())
def test_assess_matches_the_car_by_car_reference(seed: int, n_cars: int, braking: bool) -> None:
    rng = np.random.default_rng(seed)
    times = np.arange(51) * 0.1
    v = np.clip(rng.uniform(0.0, 22.0) + np.cumsum(rng.normal(0.0, 0.3, 51)), 0.0, 30.0)
    d = np.clip(rng.uniform(0.0, 12.0) + np.cumsum(rng.normal(0.0, 0.1, 51)), 0.0, 12.0)
    scenarios = [("nominal", EgoPrediction(times, np.cumsum(v) * 0.1, d), v)]
    if braking:
        scenarios.append(("leaders brake", EgoPrediction(times, np.cumsum(v) * 0.08, d), v * 0.8))
    cars = []
    for i in range(n_cars):
        car_d = float(rng.uniform(-1.0, 13.0))
        speed = float(rng.uniform(0.0, 30.0))
        cars.append(
            SceneCar(i, lane_of(car_d), 0.0, car_d, float(rng.uniform(-80, 80)), speed, 0.0)
        )
    rates = {c.id: float(rng.normal(0.0, 1.5)) for c in cars if rng.random() < 0.7}
    uncertain = {c.id for c in cars if rng.random() < 0.4}
    side = {c.id for c in cars if rng.random() < 0.3}
    got = assess(scenarios, cars, 10.0, rates, uncertain, 0, side, 6.0)
    best = (math.inf, None, None, math.inf, 10.0, "nominal")
    for index, (name, ego, ego_v) in enumerate(scenarios):
        for car in cars:
            margin, dist, required = _reference_margins(
                ego,
                ego_v,
                car,
                rates.get(car.id, 0.0),
                index == 0 and car.id in uncertain,
                10.0,
                index > 0,
                car.id in side,
            )
            k = int(np.argmin(margin))
            if margin[k] < best[0]:
                best = (margin[k], car.id, times[k], dist[k], required[k], name)
    assert (got.margin_m, got.car_id, got.at_time_s) == (best[0], best[1], best[2])
    assert (got.distance_m, got.required_m, got.scenario) == (best[3], best[4], best[5])


@given(
    d0=st.floats(0.0, 12.0),
    slope=st.floats(-0.1, 0.1),
    length=st.floats(1.0, 150.0),
    ahead=st.floats(0.0, 100.0),
)
def test_a_finished_change_keeps_its_polynomial_value(
    d0: float, slope: float, length: float, ahead: float
) -> None:
    plan = LateralPlan.between(500.0, d0, slope, 0.0, 500.0 + length, 6.0)
    s = plan.s1_m + ahead + np.arange(5.0)
    c0, c1, c2, c3, c4, c5 = plan.coef
    u = np.ones(5)
    want = c0 + u * (c1 + u * (c2 + u * (c3 + u * (c4 + u * c5))))
    assert plan.d(s).tobytes() == want.tobytes()
