"""Ego motion: the perfect controller's trimming and stepping (PROTOCOL.md §4)."""

from __future__ import annotations

import math

import pytest

from mock_sim.api import MockSim


@pytest.fixture
def sim() -> MockSim:
    return MockSim(n_cars=1)


def start(sim: MockSim) -> tuple[float, float]:
    return sim.world.x, sim.world.y


def test_behind_path_is_kept_whole(sim: MockSim) -> None:
    x0, y0 = start(sim)
    xs = [x0 + 0.4 * (i + 1) for i in range(5)]
    sim.apply_control(xs, [y0] * 5)
    assert len(sim.telemetry()["previous_path_x"]) == 5
    sim.advance(1)
    t = sim.telemetry()
    assert t["x"] == pytest.approx(xs[0], abs=1e-3)
    assert len(t["previous_path_x"]) == 4
    assert t["speed"] == pytest.approx(0.4 / 0.02 * 2.23693629, rel=1e-4)


def test_points_up_to_the_closest_are_dropped(sim: MockSim) -> None:
    x0, y0 = start(sim)
    xs = [x0 - 0.8, x0 - 0.4, x0 + 0.01, x0 + 0.4, x0 + 0.8]
    sim.apply_control(xs, [y0] * 5)
    left = sim.telemetry()["previous_path_x"]
    assert left == pytest.approx(xs[3:], abs=1e-3)


def test_exact_hit_on_point_zero_drops_it(sim: MockSim) -> None:
    x0, y0 = start(sim)
    xs = [x0, x0 + 0.4, x0 + 0.8]
    sim.apply_control(xs, [y0] * 3)
    assert sim.telemetry()["previous_path_x"] == pytest.approx(xs[1:], abs=1e-3)


def test_last_point_is_never_driven_and_car_stops(sim: MockSim) -> None:
    x0, y0 = start(sim)
    xs = [x0 + 0.4, x0 + 0.8, x0 + 1.2]
    sim.apply_control(xs, [y0] * 3)
    sim.advance(5)
    t = sim.telemetry()
    assert t["x"] == pytest.approx(x0 + 0.8, abs=1e-3)
    assert t["previous_path_x"] == [] and t["speed"] == 0
    assert t["end_path_s"] == 0 and t["end_path_d"] == 0


def test_yaw_points_from_old_position_to_the_next_point(sim: MockSim) -> None:
    x0, y0 = start(sim)
    sim.apply_control([x0 + 1.0, x0 + 1.0], [y0, y0 + 1.0])
    sim.advance(1)
    # bearing from (x0, y0) to (x0 + 1, y0 + 1) is 45 degrees.
    assert sim.telemetry()["yaw"] == pytest.approx(45.0, abs=1e-3)


def test_a_car_at_rest_or_creeping_keeps_its_heading(sim: MockSim) -> None:
    """A bearing over less than MIN_HEADING_CHORD_M is rounding noise (or atan2(0, 0) at
    rest): the ego keeps its heading rather than spin its box in place."""
    x0, y0 = start(sim)
    heading = math.radians(135.0)
    cx, cy = math.cos(heading), math.sin(heading)
    sim.apply_control([x0 + cx * k for k in (1, 2, 3)], [y0 + cy * k for k in (1, 2, 3)])
    sim.advance(2)
    assert sim.telemetry()["yaw"] == pytest.approx(135.0, abs=1e-2)
    x1, y1 = sim.world.x, sim.world.y
    for path_x, path_y in (
        ([x1] * 10, [y1] * 10),  # at rest: every point where the car is
        ([x1 + 0.001 * k for k in range(10)], [y1] * 10),  # creeping 1 mm a tick along +x
        ([x1] * 10, [y1 - 0.001 * k for k in range(10)]),  # and along -y
    ):
        sim.apply_control(path_x, path_y)
        sim.advance(3)
        assert sim.telemetry()["yaw"] == pytest.approx(135.0, abs=1e-2)
    # Moving again (a chord of a centimetre or more), the bearing is the heading.
    x2, y2 = sim.world.x, sim.world.y
    sim.apply_control([x2 + 0.02 * k for k in range(1, 10)], [y2] * 9)
    sim.advance(2)
    assert sim.telemetry()["yaw"] == pytest.approx(0.0, abs=1e-2)


def test_empty_path_holds_position(sim: MockSim) -> None:
    x0, y0 = start(sim)
    sim.apply_control([], [])
    sim.advance(3)
    t = sim.telemetry()
    assert (t["x"], t["y"], t["speed"]) == (pytest.approx(x0), pytest.approx(y0), 0)


def test_shorter_next_y_is_rejected(sim: MockSim) -> None:
    with pytest.raises(ValueError, match="next_y"):
        sim.apply_control([1.0, 2.0], [1.0])


def test_control_values_are_float32_after_7_digits(sim: MockSim) -> None:
    x0, y0 = start(sim)
    sim.apply_control([x0 + 0.123456789, x0 + 1], [y0, y0])
    assert sim.world.path_x[0] == pytest.approx(float(f"{x0 + 0.123456789:.7g}"), abs=1e-4)
    assert math.isclose(sim.world.path_x[0], float(f"{x0 + 0.123456789:.7g}"), rel_tol=1e-7)
