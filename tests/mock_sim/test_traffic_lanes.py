"""The plain-float forms of the lane-change and spawn tests (mock_sim.traffic_lanes,
mock_sim.traffic_spawn) and the ego's cheap contact test against the numpy forms they replace:
the same answers on states of real runs, and the same world, tick for tick."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mock_sim import traffic_lanes, traffic_spawn, world
from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper
from mock_sim.traffic import Traffic

_SETTINGS = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _run(profile: str, n_cars: int | None, seed: int, ticks: int) -> MockSim:
    """A scattered start driven `ticks` ticks by the lane keeper."""
    sim = MockSim(None, profile, seed, n_cars=n_cars, start="scattered")
    keeper = LaneKeeper(sim.track, laps=0.1)
    consumed = 0
    while sim.ticks < ticks:
        x, y = keeper.points(consumed)
        sim.apply_control(x, y)
        sim.advance(10)
        consumed += 10
    return sim


def _shake(tr: Traffic, rng: np.random.Generator) -> None:
    """Some cars mid lane change (holding two lanes), as the bands must handle, and some at
    other speeds (slow ones behind a spot, fast ones ahead: the braking rule's refusals)."""
    for i in np.flatnonzero(tr.active & (rng.random(tr.n) < 0.3)):
        tr.lat_target[i] = float(rng.choice([2.0, 6.0, 10.0]))
    tr.v[:] = np.where(rng.random(tr.n) < 0.5, rng.uniform(0.0, 27.0, tr.n), tr.v)


@_SETTINGS
@given(
    profile=st.sampled_from(["udacity", "dense"]),
    n_cars=st.sampled_from([2, 12, 24, 60]),
    seed=st.integers(0, 10**6),
    ticks=st.integers(1, 40).map(lambda k: 10 * k),
    ego_offset_m=st.floats(-70.0, 70.0),
    ego_d=st.sampled_from([2.0, 6.0, 7.5, 10.0]),
)
def test_target_lane_safe_over_floats_equals_the_numpy_form(
    profile: str, n_cars: int, seed: int, ticks: int, ego_offset_m: float, ego_d: float
) -> None:
    sim = _run(profile, n_cars, seed, ticks)
    tr = sim.world.traffic
    _shake(tr, np.random.default_rng(seed))
    s_all, lat_all = tr.current_s_lat()
    scales = tr.s_scales()
    for i in np.flatnonzero(tr.active).tolist():
        # The ego near car i (ahead, behind, or across the loop's seam), at some speed.
        ego = ((float(s_all[i]) + ego_offset_m) % tr.track.max_s, ego_d, 8.0 + i % 20)
        arrays = tr._bodies(ego, s_all, lat_all, scales[1])
        floats = tr._bodies_floats(ego, s_all, lat_all, scales[1])
        for centre in (2.0, 6.0, 10.0):
            ref = tr._target_lane_safe(i, centre, arrays, scales)
            assert tr._target_lane_safe_floats(i, centre, floats, scales) == ref
            band = tr._band_floats(centre, floats)
            assert tr._target_lane_safe_floats(i, centre, floats, scales, band) == ref


@_SETTINGS
@given(
    profile=st.sampled_from(["udacity", "dense"]),
    n_cars=st.sampled_from([2, 12, 24, 60, 200]),
    seed=st.integers(0, 10**6),
    ticks=st.integers(1, 40).map(lambda k: 10 * k),
    ego_known=st.booleans(),
)
def test_spawn_spots_over_floats_equal_the_numpy_table(
    profile: str, n_cars: int, seed: int, ticks: int, ego_known: bool
) -> None:
    sim = _run(profile, n_cars, seed, ticks)
    w, tr = sim.world, sim.world.traffic
    _shake(tr, np.random.default_rng(seed))
    cfg = tr.config
    offsets = (*cfg.behind_offsets, *cfg.ahead_offsets)
    n_behind = len(cfg.behind_offsets)
    ego = (w.s, w.d, w.speed_mps) if ego_known else (math.nan, math.nan, 0.0)
    s_all, _ = tr.current_s_lat()
    near_wp = np.searchsorted(tr.track.s_cum, s_all, side="right") - 1
    for i in range(tr.n):  # each car as the one respawned, round the ego or the next car
        base = w.wp if i % 3 == 0 else int(near_wp[(i + 1) % tr.n])
        wps = np.array([(base + o) % tr.n_wp for o in offsets])
        others = tr.active.copy()
        others[i] = False
        table = tr._spawn_spots_safe(others, wps, np.array([2.0, 6.0, 10.0]), n_behind, ego)
        bodies = tr._spot_bodies(others, ego)
        fast = [
            [
                tr._spot_safe_floats(bodies, int(wps[r]), lane, r < n_behind, ego)
                for lane in range(3)
            ]
            for r in range(wps.size)
        ]
        assert fast == table


def _world_digest(profile: str, n_cars: int | None, seed: int, ticks: int) -> str:
    sim = MockSim(None, profile, seed, n_cars=n_cars, start="scattered")
    keeper = LaneKeeper(sim.track, laps=0.1)
    w, tr = sim.world, sim.world.traffic
    digest = hashlib.sha256()
    consumed = 0
    while sim.ticks < ticks:
        x, y = keeper.points(consumed)
        sim.apply_control(x, y)
        for _ in range(3):
            sim.advance(1)
            state = np.stack([tr.x, tr.y, tr.v, tr.lat, tr.lat_target, tr.safe_accel])
            digest.update(state.tobytes())
            digest.update(repr((w.monitor.flags.collision, w.last_collider)).encode())
        consumed += 3
    return digest.hexdigest()


@pytest.mark.parametrize(
    ("profile", "n_cars", "seed"),
    [("dense", None, 11), ("dense", 60, 12), ("udacity", 12, 13), ("dense", 2, 14)],
)
def test_fast_forms_leave_the_world_unchanged(
    monkeypatch: pytest.MonkeyPatch, profile: str, n_cars: int | None, seed: int
) -> None:
    fast = _world_digest(profile, n_cars, seed, 900)
    monkeypatch.setattr(traffic_lanes, "FLOAT_LANE_CARS", 0)
    monkeypatch.setattr(traffic_spawn, "FLOAT_SPAWN_CARS", 0)
    monkeypatch.setattr(world, "apart_across", lambda *args: False)
    assert fast == _world_digest(profile, n_cars, seed, 900)
