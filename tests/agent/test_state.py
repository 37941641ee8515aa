"""The paper's 45x3 grid and 3-vector on hand-made scenes."""

from __future__ import annotations

import numpy as np
import pytest

from agent.state import COLUMNS, EMPTY, GRID_SHAPE, ROWS, car_rows, encode, normalised_speed
from tests.agent.helpers import car, scene


def test_empty_road_is_all_ones_but_the_ego() -> None:
    grid = encode(scene(ego_lane=1, ego_speed_mph=40.0))["grid"].reshape(ROWS, COLUMNS)
    assert grid.size == GRID_SHAPE[0] and grid.dtype == np.float32
    ego_cells = np.argwhere(grid != EMPTY)
    # The ego fills rows 28..31 (gaps -4..+4 m) of its own lane, with +speed/100.
    assert sorted(map(tuple, ego_cells)) == [(r, 1) for r in (28, 29, 30, 31)]
    assert grid[28:32, 1] == pytest.approx(0.40, abs=1e-6)


def test_other_car_is_negative_in_its_lane_and_rows() -> None:
    # A car 20 m ahead in the left lane at 30 MPH: rows floor((60 - 24) / 2) = 18 .. 21.
    grid = encode(scene(ego_lane=1, cars=(car(3, 0, 20.0, 30.0),)))["grid"].reshape(ROWS, COLUMNS)
    assert np.all(grid[18:22, 0] == pytest.approx(-0.30, abs=1e-6))
    assert np.all(grid[:18, 0] == EMPTY) and np.all(grid[22:, 0] == EMPTY)
    assert np.all(grid[:, 2] == EMPTY)


def test_cars_at_the_edges_are_clipped_or_dropped() -> None:
    assert list(car_rows(59.0)) == [0, 1]  # spans 55..63 m: only rows 0 and 1 (56..60 m)
    assert list(car_rows(64.0)) == []  # spans 60..68 m: outside
    assert list(car_rows(-28.0)) == [42, 43, 44]
    assert list(car_rows(-34.0)) == []
    grid = encode(scene(cars=(car(1, 2, 80.0, 45.0), car(2, 2, -40.0, 45.0))))["grid"].reshape(
        ROWS, COLUMNS
    )
    assert np.all(grid[:, 2] == EMPTY)


def test_ego_wins_over_an_overlapping_car() -> None:
    grid = encode(scene(ego_lane=1, ego_speed_mph=45.0, cars=(car(1, 1, 1.0, 30.0),)))[
        "grid"
    ].reshape(ROWS, COLUMNS)
    assert np.all(grid[28:32, 1] == pytest.approx(0.45, abs=1e-6))
    assert grid[27, 1] == pytest.approx(-0.30, abs=1e-6)  # the car's front row still shows


def test_speed_normalisation_stays_in_the_papers_range() -> None:
    assert normalised_speed(0.0) == 0.0
    assert normalised_speed(49.5 / 2.23693629) == pytest.approx(0.495)
    assert normalised_speed(60.0 / 2.23693629) < 0.5
    assert normalised_speed(-1.0) == 0.0


@pytest.mark.parametrize(("lane", "left", "right"), [(0, 0.0, 1.0), (1, 1.0, 1.0), (2, 1.0, 0.0)])
def test_vector_says_which_lanes_exist(lane: int, left: float, right: float) -> None:
    vector = encode(scene(ego_lane=lane, ego_speed_mph=25.0))["vector"]
    assert vector.dtype == np.float32
    assert vector.tolist() == pytest.approx([0.25, left, right])
