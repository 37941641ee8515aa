"""The per-frame loop's small rewrites (issue 11, round nine) give what the forms they
replaced gave: each reference below is the earlier implementation, kept here (not in the
product). Equality is exact: the lap fingerprint (scripts/lap_fingerprint.py) relies on it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from planner.lateral import LateralPlan
from planner.manoeuvre import (
    SPEED_CHANGE_MPS2,
    STRADDLE_BANDS_M,
    TRAFFIC_MIN_CRUISE_MPS,
    in_straddle_band,
)
from planner.messages import Telemetry, validation_reason
from planner.scene import Scene, SceneCar
from planner.sent_path import MATCH_TOLERANCE_M, SentPath, matches
from planner.track import Track
from planner.traffic_history import (
    HARD_BRAKING_MPS2,
    MAX_LATERAL_MPS,
    RESPAWN_JUMP_M,
    TrafficHistory,
)

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
FINITE = st.floats(-1e4, 1e4, allow_nan=False)


# ---- in_straddle_band ----------------------------------------------------------------------
def _reference_in_straddle_band(d_m: float) -> bool:
    return any(lo < d_m < hi for lo, hi in STRADDLE_BANDS_M)


@given(st.one_of(ANY_FLOAT, st.sampled_from([3.05, 4.95, 7.05, 8.95, 4.0, 8.0, 6.0, -0.0])))
def test_in_straddle_band_matches_the_generator_form(d_m: float) -> None:
    got = in_straddle_band(d_m)
    assert type(got) is bool
    assert got == _reference_in_straddle_band(d_m)


# ---- Telemetry's id checks -----------------------------------------------------------------
def _frame(ids: list[Any]) -> dict[str, Any]:
    return {
        "x": 1.0,
        "y": 2.0,
        "yaw": 0.0,
        "speed": 10.0,
        "s": 5.0,
        "d": 6.0,
        "previous_path_x": [1.0, 2.0],
        "previous_path_y": [3.0, 4.0],
        "end_path_s": 7.0,
        "end_path_d": 6.0,
        "sensor_fusion": [[i, 1.0, 2.0, 3.0, 0.0, 50.0, 6.0] for i in ids],
    }


def _reference_id_reason(ids: list[float]) -> str | None:
    """What the earlier model validator said about validated ids (None: accepted)."""
    if not all(float(i).is_integer() for i in ids):
        return "sensor_id_not_integral"
    if len(set(ids)) != len(ids):
        return "sensor_id_duplicate"
    return None


SENSOR_IDS = st.one_of(
    st.integers(0, 1_000_000), st.floats(0.0, 1_000_000.0), st.sampled_from([0.5, 3.0, 7])
)


@given(st.lists(SENSOR_IDS, max_size=12))
def test_sensor_id_checks_give_the_earlier_reasons(ids: list[Any]) -> None:
    expected = _reference_id_reason([float(i) for i in ids])
    try:
        telemetry = Telemetry.model_validate(_frame(ids))
    except ValidationError as error:
        assert validation_reason(error) == expected
    else:
        assert expected is None
        assert all(type(row[0]) is float for row in telemetry.sensor_fusion)


def test_sensor_id_checks_reject_what_they_did() -> None:
    for ids, reason in (([0, 1.5], "sensor_id_not_integral"), ([3, 3.0], "sensor_id_duplicate")):
        with pytest.raises(ValidationError) as caught:
            Telemetry.model_validate(_frame(ids))
        assert validation_reason(caught.value) == reason


# ---- LateralPlan's peak curvature ----------------------------------------------------------
def _reference_peak(plan: LateralPlan) -> float:
    if not plan.s1_m > plan.s0_m:
        return 0.0
    _, _, c2, c3, c4, c5 = plan.coef
    us = np.linspace(0.0, 1.0, 21)
    duu = 2 * c2 + us * (6 * c3 + us * (12 * c4 + us * 20 * c5))
    return float(np.abs(duu).max()) / (plan.length_m * plan.length_m)


@settings(max_examples=200)
@given(FINITE, st.floats(-12.0, 12.0), st.floats(-1.0, 1.0), st.floats(-0.1, 0.1), FINITE)
def test_peak_curvature_has_the_bits_of_a_fresh_linspace(
    s0: float, d0: float, slope: float, curv: float, length: float
) -> None:
    s1 = s0 + abs(length) + 1.0
    for plan in (LateralPlan.between(s0, d0, slope, curv, s1, 6.0), LateralPlan.hold(d0, s0)):
        assert struct_bits(plan.peak_curvature_per_m) == struct_bits(_reference_peak(plan))


def struct_bits(value: float) -> bytes:
    return np.float64(value).tobytes()


# ---- matches (sent path vs previous_path) --------------------------------------------------
def _reference_matches(sent: SentPath, consumed: int, t: Any) -> bool:
    n_prev = len(t.previous_path_x)
    if consumed < 0 or consumed > len(sent):
        return False
    if n_prev == 0:
        return True
    return bool(
        abs(sent.x[consumed] - t.previous_path_x[0]) < MATCH_TOLERANCE_M
        and abs(sent.y[consumed] - t.previous_path_y[0]) < MATCH_TOLERANCE_M
    )


# Offsets of previous_path[0] from our point: about the tolerance, on both sides of it.
NEAR_TOLERANCE = st.one_of(
    st.sampled_from([0.0, 0.049, 0.05, 0.051, 0.07, -0.049, -0.05, -0.07]), st.floats(-0.1, 0.1)
)


class _Prev:
    def __init__(self, xs: list[float], ys: list[float]) -> None:
        self.previous_path_x = tuple(xs)
        self.previous_path_y = tuple(ys)


@given(
    st.lists(st.tuples(FINITE, FINITE), min_size=1, max_size=8),
    st.integers(-2, 9),
    NEAR_TOLERANCE,
    NEAR_TOLERANCE,
    st.integers(0, 3),
)
def test_matches_gives_what_the_numpy_scalar_form_gave(
    points: list[tuple[float, float]], consumed: int, dx: float, dy: float, n_prev: int
) -> None:
    block = np.zeros((6, len(points)))
    block[0] = [p[0] for p in points]
    block[1] = [p[1] for p in points]
    sent = SentPath(block)
    j = min(max(consumed, 0), len(points) - 1)
    prev = _Prev([points[j][0] + dx] * n_prev, [points[j][1] + dy] * n_prev)
    try:
        expected: bool | type[Exception] = _reference_matches(sent, consumed, prev)
    except IndexError:
        expected = IndexError
    if expected is IndexError:
        with pytest.raises(IndexError):
            matches(sent, consumed, prev)  # type: ignore[arg-type]
    else:
        assert matches(sent, consumed, prev) == expected  # type: ignore[arg-type]


# ---- TrafficHistory.update -----------------------------------------------------------------
class _ReferenceHistory(TrafficHistory):
    """The earlier update: a set filled car by car, the sweep for gone cars every frame."""

    def update(self, scene: Scene, now_s: float, window_s: float, track: Track) -> None:
        refs = self.lateral_ref
        seen = set()
        for c in scene.cars:
            seen.add(c.id)
            ref = refs.get(c.id)
            if ref is None:
                refs[c.id] = (now_s, c.s_m, c.d_m)
                self.lateral_speed[c.id] = 0.0
                self.speed_ref[c.id] = c.speed_mps
                self.uncertain.add(c.id)
                continue
            dt = now_s - ref[0]
            if dt < window_s - 1e-9:
                continue
            accel = (c.speed_mps - self.speed_ref.get(c.id, c.speed_mps)) / dt
            if accel < -HARD_BRAKING_MPS2:
                self.braking.add(c.id)
            else:
                self.braking.discard(c.id)
            dv = abs(accel)
            if dv > SPEED_CHANGE_MPS2 or c.speed_mps < TRAFFIC_MIN_CRUISE_MPS:
                self.uncertain.add(c.id)
            else:
                self.uncertain.discard(c.id)
            self.speed_ref[c.id] = c.speed_mps
            ds = abs(track.wrap_gap_m(c.s_m - ref[1]))
            vd = (c.d_m - ref[2]) / dt
            if ds > c.speed_mps * dt + RESPAWN_JUMP_M or abs(vd) > MAX_LATERAL_MPS:
                vd = 0.0
            self.lateral_speed[c.id] = vd
            refs[c.id] = (now_s, c.s_m, c.d_m)
        for gone in [i for i in refs if i not in seen]:
            del refs[gone]
            self.lateral_speed.pop(gone, None)
            self.speed_ref.pop(gone, None)
            self.uncertain.discard(gone)
            self.braking.discard(gone)


class _Track:
    max_s = 1000.0

    def wrap_gap_m(self, gap: float) -> float:
        return (gap + 500.0) % 1000.0 - 500.0


CAR = st.tuples(
    st.integers(0, 6), st.floats(0.0, 999.0), st.floats(-2.0, 14.0), st.floats(0.0, 30.0)
)


def _scene(cars: list[tuple[int, float, float, float]]) -> Scene:
    unique = {c[0]: c for c in cars}  # ids are unique in a scene (validated telemetry)
    return Scene(
        ego_s_m=0.0,
        ego_d_m=6.0,
        ego_speed_mps=20.0,
        ego_lane=1,
        target_lane=1,
        lane_change_active=False,
        cars=tuple(SceneCar(i, 1, s, d, s, v, v - 20.0) for i, s, d, v in unique.values()),
        track_length_m=1000.0,
    )


# Frame steps as the controller's clock takes them (sums of 0.02 s: the window is reached within
# rounding, which the 1e-9 allows for) and arbitrary ones.
STEP_S = st.one_of(st.sampled_from([0.02, 0.04, 0.06, 0.1, 0.2]), st.floats(0.0, 0.6))


@settings(max_examples=150)
@given(st.lists(st.tuples(st.lists(CAR, max_size=5), STEP_S), max_size=30))
def test_traffic_history_update_matches_the_earlier_form(
    frames: list[tuple[list[tuple[int, float, float, float]], float]],
) -> None:
    got, ref = TrafficHistory(), _ReferenceHistory()
    track: Any = _Track()
    now = 0.0
    for cars, step_s in frames:
        now += step_s
        scene = _scene(cars)
        got.update(scene, now, 0.2, track)
        ref.update(scene, now, 0.2, track)
        for name in ("lateral_ref", "lateral_speed", "speed_ref", "uncertain", "braking"):
            a, b = getattr(got, name), getattr(ref, name)
            assert a == b, name
            if isinstance(a, dict):
                assert list(a) == list(b), name  # same insertion order too
