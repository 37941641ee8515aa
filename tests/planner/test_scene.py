"""Scene building: SI units, lanes, wrapped gaps, parked and far cars dropped."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.scene import build_scene, lane_of
from planner.track import Track
from tests.planner.harness import Car, EgoSim


def test_scene_from_telemetry(generated_track: Track) -> None:
    t = generated_track
    cars = [Car(0, 130.0, 2.0, 15.0), Car(1, 80.0, 10.0, 25.0), Car(2, 500.0, 6.0, 20.0)]
    sim = EgoSim.at(t, 100.0, 6.0, cars)
    tel = sim.telemetry(speed_mps=20.0)
    obj = tel.model_dump(by_alias=True)
    obj["sensor_fusion"] = [*obj["sensor_fusion"], [7, 775.99, 1421.6, 0, 0, 6721.839, -277.6729]]
    scene = build_scene(type(tel).model_validate(obj), t, range_m=200.0)
    assert scene.ego_s_m == pytest.approx(100.0, abs=1e-6)
    assert scene.ego_lane == 1
    assert scene.ego_speed_mps == pytest.approx(20.0, rel=1e-6)
    by_id = {c.id: c for c in scene.cars}
    assert set(by_id) == {0, 1}  # 2 is too far, 7 is parked
    assert by_id[0].lane == 0 and by_id[0].gap_m == pytest.approx(30.0, abs=1e-3)
    assert by_id[0].speed_mps == pytest.approx(15.0, rel=1e-3)
    assert by_id[0].rel_speed_mps == pytest.approx(-5.0, rel=1e-3)
    assert by_id[1].lane == 2 and by_id[1].gap_m == pytest.approx(-20.0, abs=1e-3)
    assert scene.leader(0) is by_id[0] and scene.follower(2) is by_id[1]
    assert scene.leader(1) is None


def test_gap_wraps_across_the_finish_line(generated_track: Track) -> None:
    t = generated_track
    sim = EgoSim.at(t, t.max_s - 10.0, 6.0, [Car(0, t.max_s + 15.0, 6.0, 20.0)])
    scene = build_scene(sim.telemetry(speed_mps=20.0), t)
    assert scene.cars[0].gap_m == pytest.approx(25.0, abs=1e-3)
    assert scene.cars[0].s_m == pytest.approx(15.0, abs=1e-3)


def test_lane_of() -> None:
    assert [lane_of(d) for d in (-0.5, 1.9, 4.0, 7.99, 8.0, 12.5)] == [0, 0, 1, 1, 2, 2]


@settings(max_examples=40, deadline=None)
@given(ds=st.lists(st.floats(0.0, 12.9), min_size=1, max_size=8))
def test_scene_lanes_are_lane_of_every_car_s_d(generated_track: Track, ds: list[float]) -> None:
    """The scene's inlined lane rule is lane_of, on the lane lines and the edges of the road
    too (cars reported at d < 0 are parked ones, dropped before)."""
    cars = [Car(i, 130.0 + 10.0 * i, d, 15.0) for i, d in enumerate([*ds, 0.0, 4.0, 8.0, 12.0])]
    sim = EgoSim.at(generated_track, 100.0, 6.0, cars)
    scene = build_scene(sim.telemetry(speed_mps=20.0), generated_track)
    assert len(scene.cars) == len(cars)
    assert all(c.lane == lane_of(c.d_m) for c in scene.cars)
