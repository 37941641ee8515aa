"""Traffic (PROTOCOL.md §8): parked start, spawn cadence, speeds, following, seeding."""

from __future__ import annotations

import numpy as np
import pytest

from mock_sim.api import MockSim
from mock_sim.traffic import MPS_TO_MPH, TRAFFIC_PROFILES, Traffic, TrafficConfig, lane_index


def hold_still(sim: MockSim, ticks: int) -> None:
    sim.apply_control([], [])
    sim.advance(ticks)


def test_twelve_cars_parked_until_traffic_ramps_up() -> None:
    sim = MockSim()
    rows = sim.telemetry()["sensor_fusion"]
    assert len(rows) == 12 and all(r[6] < -200 and r[3] == 0 and r[4] == 0 for r in rows)
    sim.advance(1)  # first spawn check on the first frame: 1 to 3 cars
    first = int(sim.world.traffic.active.sum())
    assert 1 <= first <= 3
    hold_still(sim, 60 * 50)
    active = sim.world.traffic.active
    assert active.sum() > first
    on_road = [r for r in sim.telemetry()["sensor_fusion"] if 0 <= r[6] <= 12]
    assert len(on_road) == int(active.sum())


def test_speeds_stay_within_max_speed_and_spawns_near_ego() -> None:
    sim = MockSim(seed=4)
    hold_still(sim, 40 * 50)
    tr = sim.world.traffic
    act = tr.active
    assert np.all(tr.vmax_mph[act] >= 40.0) and np.all(tr.vmax_mph[act] <= 60.0)
    assert np.all(tr.v[act] <= tr.vmax[act] + 1e-9)
    ego = np.array([sim.world.x, sim.world.y])
    dist = np.hypot(tr.x[act] - ego[0], tr.y[act] - ego[1])
    assert np.all(dist < 2000.0)


def test_same_seed_same_traffic_different_seed_differs() -> None:
    a, b, c = MockSim(seed=7), MockSim(seed=7), MockSim(seed=8)
    for sim in (a, b, c):
        hold_still(sim, 1500)
    assert a.telemetry() == b.telemetry()
    assert a.telemetry() != c.telemetry()
    a.reset()
    hold_still(a, 1500)
    assert a.telemetry() == b.telemetry()


def test_advance_chunking_does_not_change_the_world() -> None:
    a, b = MockSim(seed=3), MockSim(seed=3)
    a.apply_control([], [])
    b.apply_control([], [])
    a.advance(777)
    for _ in range(777):
        b.advance(1)
    assert a.telemetry() == b.telemetry()


def test_follower_brakes_with_the_unit_bug() -> None:
    sim = MockSim(n_cars=2, start="scattered", seed=1)
    tr: Traffic = sim.world.traffic
    # Put car 1 15 m ahead of car 0 in the same lane, both at 20 m/s, car 0 max 55 MPH.
    wp = 10
    tr._place(0, wp, 6.0, 55.0)
    tr._place(1, wp, 6.0, 45.0)
    tr.f[1] = 15.0 / tr.length[1] + tr.f[0]
    tr.v[:] = 20.0
    tr.x[1] = tr.ax[1] + tr.ux[1] * tr.f[1] * tr.length[1]
    tr.y[1] = tr.ay[1] + tr.uy[1] * tr.f[1] * tr.length[1]
    tr.sense(0, 0.0, 0.0, 0.0, 0.0, 6.0)
    # Leader's 20 m/s taken as 20 MPH.
    assert tr.desired_mph[0] == pytest.approx(tr.v[1])
    assert tr.desired_mph[1] == pytest.approx(45.0)


def test_dense_profile_has_more_cars_and_cut_ins() -> None:
    dense = TRAFFIC_PROFILES["dense"]
    udacity = TRAFFIC_PROFILES["udacity"]
    assert dense.n_cars > udacity.n_cars
    assert dense.spontaneous_lane_changes and not udacity.spontaneous_lane_changes
    assert max(dense.ahead_offsets) < min(udacity.ahead_offsets)
    sim = MockSim(traffic="dense")
    assert len(sim.telemetry()["sensor_fusion"]) == dense.n_cars
    assert isinstance(dense, TrafficConfig)


def test_traffic_cars_change_lanes_when_blocked() -> None:
    sim = MockSim(traffic="dense", n_cars=30, start="scattered", seed=2)
    lat0 = sim.world.traffic.lat.copy()
    hold_still(sim, 3000)
    assert np.any(np.abs(sim.world.traffic.lat - lat0) > 3.9)


def test_unknown_profile_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown traffic profile"):
        MockSim(traffic="rush")
    assert pytest.approx(2.23693629) == MPS_TO_MPH


def test_lane_index_matches_the_rint_clip_form() -> None:
    rng = np.random.default_rng(2)
    edges = np.array([-2.0, 0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 1e9])
    lat = np.concatenate(
        (
            rng.uniform(-5.0, 20.0, 20000),
            edges,
            np.nextafter(edges, -np.inf),
            np.nextafter(edges, np.inf),
        )
    )
    reference = np.clip(np.rint((lat - 2.0) / 4.0), 0, 2).astype(np.int64)
    assert np.array_equal(lane_index(lat), reference)


@pytest.mark.parametrize("profile", ["udacity", "dense"])
def test_no_cut_in_where_the_ego_could_not_stop(profile: str) -> None:
    # Car 0 in lane 2 (d 10) wants lane 1, where the ego drives at 22 m/s. A car cut in 13.5 m
    # ahead of the ego at 23 m/s and braked to 2.5 m/s (dense, before): traffic may only move
    # in where the ego, braking as its controller can, still stops for it.
    assert TRAFFIC_PROFILES[profile].ego_clear_gap_m == 20.0  # PROTOCOL.md §8, both profiles
    sim = MockSim(traffic=profile, n_cars=1, start="parked")
    tr = sim.world.traffic
    tr._place(0, 40, 10.0, 50.0)
    tr.v[0] = 15.0
    s_all, lat_all = tr.current_s_lat()
    s_car = float(s_all[0])

    def allowed(ego_behind_m: float, ego_v_mps: float) -> bool:
        bodies = tr._bodies(
            (s_car - ego_behind_m, 6.0, ego_v_mps), s_all, lat_all, tr.s_scales()[1]
        )
        return tr._target_lane_safe(0, 6.0, bodies, tr.s_scales())

    assert not allowed(25.0, 22.0)  # it needs 51 m to stop, it has 28
    assert allowed(60.0, 22.0)
    assert allowed(25.0, 10.0)  # slower than the car: room to spare
