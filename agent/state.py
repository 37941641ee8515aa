"""The paper's state (Sec. III-B.1 and Fig. 4): a 45x3 occupancy grid plus a 3-vector.

Grid: rows are 2 m slices of the road along s, from 60 m ahead of the ego (row 0) to 30 m
behind it (row 44); columns are the three lanes (0 left .. 2 right), absolute, so the ego's
column moves with it. Every car fills 4 consecutive rows (8 m, the span of a 5.5 m car in the
worst alignment) in its lane, centred on its reported s. The ego's cells hold its normalised
speed (positive), other cars' cells hold minus their normalised speed, empty cells hold 1.
The ego is written last, so it is never hidden by a car that overlaps it.

Normalised speed: v_mph / 100, clipped to [0, 0.499]. The ego never exceeds 50 MPH, so for it
this is exact and inside the paper's [0, 0.5); traffic can drive up to 60 MPH and is clipped
at the top of the range (the sign, not the magnitude, says who is who; the safety check, not
the grid, handles fast cars behind).

Vector: (normalised ego speed, 1 if a lane exists to the left of the ego's lane, 1 if one
exists to the right). All arrays are float32.

The "lookahead" state (ours, not the paper's) appends six numbers to the vector: for each lane
0..2, the gap to its nearest car ahead over 200 m (the scene's range; 1 when there is none) and
that car's normalised speed (0.5 when there is none: an empty lane flows at the limit). The grid
stops at 60 m; these say which lane flows better beyond it, which the sensor fusion reports.
"""

from __future__ import annotations

import numpy as np

from planner.scene import Scene

ROWS = 45
COLUMNS = 3
ROW_M = 2.0
AHEAD_M = 60.0
BEHIND_M = 30.0
CAR_ROWS = 4
EMPTY = 1.0
MPS_TO_MPH = 2.23693629
SPEED_SCALE_MPH = 100.0
MAX_NORMALISED_SPEED = 0.499

# Flat (row-major: index = row * 3 + lane), so that Gymnasium tools take it as the vector it is
# rather than as an image (SB3's env checker warns on 2-D and 3-D boxes); the network reshapes.
GRID_SHAPE = (ROWS * COLUMNS,)
VECTOR_SIZE = 3  # the paper's vector
LOOKAHEAD_M = 200.0
FREE_LANE_SPEED = 0.5
STATES: dict[str, int] = {"paper": VECTOR_SIZE, "lookahead": VECTOR_SIZE + 2 * COLUMNS}


def vector_size(state: str = "paper") -> int:
    """Length of the vector input of a state variant ("paper" or "lookahead")."""
    if state not in STATES:
        raise ValueError(f"unknown state {state!r}; choose from {', '.join(STATES)}")
    return STATES[state]


def normalised_speed(speed_mps: float) -> float:
    """Speed in MPH / 100, clipped into [0, 0.499] (the paper's [0, 0.5))."""
    value = speed_mps * MPS_TO_MPH / SPEED_SCALE_MPH
    return float(min(max(value, 0.0), MAX_NORMALISED_SPEED))


def car_rows(gap_m: float) -> range:
    """Grid rows covered by a car whose centre is `gap_m` ahead of the ego (negative: behind).

    Row r spans gaps [60 - 2(r + 1), 60 - 2r). A car spans [gap - 4, gap + 4) -> 4 rows,
    clipped to the grid (a car half out of range shows only its visible part).
    """
    first = int(np.floor((AHEAD_M - (gap_m + CAR_ROWS * ROW_M / 2.0)) / ROW_M))
    return range(max(first, 0), min(first + CAR_ROWS, ROWS))


def encode_grid(scene: Scene) -> np.ndarray:
    """The 45x3 grid of `scene` (see the module docstring for the layout)."""
    grid = np.full((ROWS, COLUMNS), EMPTY, dtype=np.float32)
    for car in scene.cars:
        if not 0 <= car.lane < COLUMNS:
            continue
        for row in car_rows(car.gap_m):
            grid[row, car.lane] = -normalised_speed(car.speed_mps)
    if 0 <= scene.ego_lane < COLUMNS:
        for row in car_rows(0.0):
            grid[row, scene.ego_lane] = normalised_speed(scene.ego_speed_mps)
    return grid.reshape(GRID_SHAPE)


def encode_vector(scene: Scene) -> np.ndarray:
    """(normalised ego speed, left lane exists, right lane exists)."""
    return np.array(
        [
            normalised_speed(scene.ego_speed_mps),
            1.0 if scene.has_lane(scene.ego_lane - 1) else 0.0,
            1.0 if scene.has_lane(scene.ego_lane + 1) else 0.0,
        ],
        dtype=np.float32,
    )


def encode_lookahead(scene: Scene) -> np.ndarray:
    """Per lane: (gap to the car ahead / 200 m, its normalised speed); (1, 0.5) when free."""
    values: list[float] = []
    for lane in range(COLUMNS):
        leader = scene.leader(lane)
        if leader is None or leader.gap_m > LOOKAHEAD_M:
            values += [1.0, FREE_LANE_SPEED]
        else:
            values += [leader.gap_m / LOOKAHEAD_M, normalised_speed(leader.speed_mps)]
    return np.array(values, dtype=np.float32)


def encode(scene: Scene, state: str = "paper") -> dict[str, np.ndarray]:
    """The observation the env emits and the network takes: {"grid": 135 (45x3 flat), "vector": 3}
    ("vector": 9 for the lookahead state)."""
    vector = encode_vector(scene)
    if state == "lookahead":
        vector = np.concatenate([vector, encode_lookahead(scene)])
    elif state != "paper":
        raise ValueError(f"unknown state {state!r}; choose from {', '.join(STATES)}")
    return {"grid": encode_grid(scene), "vector": vector}
