"""Scene: one structured, SI-unit snapshot of the road around the ego, built per telemetry frame.

Lanes are numbered 0 (left, next to the centre line) to 2 (right). Gaps are signed distances
along the track from the ego's s to the other car's s, wrapped into [-L/2, L/2) so that a car
just past the start/finish line is still "ahead". Parked (off-road) and far cars are dropped.
`build_scene` makes one from validated telemetry and the track.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from itertools import chain
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

from planner.spline_kernels import project_point

if TYPE_CHECKING:
    from planner.messages import Telemetry
    from planner.track import Track

LANE_WIDTH_M = 4.0
LANE_COUNT = 3
MPH_TO_MPS = 0.44704
SENSOR_COLUMNS = 7  # a sensor_fusion row: id, x, y, vx, vy, s, d
FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class SceneCar:
    """Another same-direction car, relative to the ego."""

    id: int
    lane: int
    s_m: float
    d_m: float
    gap_m: float  # signed: > 0 ahead of the ego, < 0 behind (wrap handled)
    speed_mps: float
    rel_speed_mps: float  # this car's speed minus the ego's


@dataclass(frozen=True, slots=True)
class Scene:
    """What policies see. Built by the controller from validated telemetry."""

    ego_s_m: float
    ego_d_m: float
    ego_speed_mps: float
    ego_lane: int
    target_lane: int
    lane_change_active: bool
    cars: tuple[SceneCar, ...]
    track_length_m: float
    lane_count: int = LANE_COUNT

    def leader(self, lane: int) -> SceneCar | None:
        """The nearest car ahead of the ego in `lane` (gap >= 0), if any."""
        ahead = [c for c in self.cars if c.lane == lane and c.gap_m >= 0.0]
        return min(ahead, key=lambda c: c.gap_m) if ahead else None

    def follower(self, lane: int) -> SceneCar | None:
        """The nearest car behind the ego in `lane` (gap < 0), if any."""
        behind = [c for c in self.cars if c.lane == lane and c.gap_m < 0.0]
        return max(behind, key=lambda c: c.gap_m) if behind else None

    def has_lane(self, lane: int) -> bool:
        return 0 <= lane < self.lane_count


def lane_of(d_m: float) -> int:
    """Lane index of a lateral offset: 0 for d < 4, 1 for [4, 8), 2 for d >= 8 (clipped)."""
    return min(LANE_COUNT - 1, max(0, int(d_m // LANE_WIDTH_M)))


def lane_centre_m(lane: int) -> float:
    return (lane + 0.5) * LANE_WIDTH_M


# Cars whose own Frenet d falls outside this band are off our carriageway.
_ROAD_D_MIN_M = -1.0
_ROAD_D_MAX_M = LANE_COUNT * LANE_WIDTH_M + 1.0


def build_scene(
    telemetry: Telemetry,
    track: Track,
    *,
    target_lane: int | None = None,
    lane_change_active: bool = False,
    range_m: float = 200.0,
) -> Scene:
    """One SI snapshot from validated telemetry, on our own Frenet frame.

    The ego and every car get their s and d from their (x, y) through `track.to_frenet`, so gaps
    and lanes are consistent with the planned path; the simulator's reported s and d are only
    used to drop parked cars (d < 0, off-road at start). `end_path_s/d` are never read: the
    simulator computes them against the wrong segment (PROTOCOL.md §5.3).
    """
    sensor = telemetry.sensor_fusion
    flat = np.fromiter(chain.from_iterable(sensor), np.float64, SENSOR_COLUMNS * len(sensor))
    ego_speed = telemetry.speed_mph * MPH_TO_MPS
    ego = np.array((telemetry.x_m, telemetry.y_m, telemetry.s_m, ego_speed), dtype=np.float64)
    rows = track.kernel_rows
    h = track.knot_spacing_m
    out = _scene_kernel(rows, h, track.max_s, ego, flat, float(range_m))
    if not len(out):
        # A point where Newton from the simulator's s did not converge: the general
        # projection (planner/track.py `to_frenet_lists` redoes it from the nearest sample).
        kept = _on_road_rows(flat)
        s_list, d_list = track.to_frenet_lists(
            (telemetry.x_m, *flat[kept + 1].tolist()),
            (telemetry.y_m, *flat[kept + 2].tolist()),
            (telemetry.s_m, *flat[kept + 5].tolist()),
        )
        out = _cars_kernel(
            flat, kept, np.array(s_list), np.array(d_list), ego_speed, track.max_s, range_m
        )
    ego_row, *car_rows = out.tolist()
    ego_s, ego_d = ego_row[0], ego_row[1]
    ego_lane = lane_of(ego_d)
    return Scene(
        ego_s_m=ego_s,
        ego_d_m=ego_d,
        ego_speed_mps=ego_speed,
        ego_lane=ego_lane,
        target_lane=ego_lane if target_lane is None else target_lane,
        lane_change_active=lane_change_active,
        cars=_scene_cars(car_rows),
        track_length_m=track.max_s,
    )


def _scene_cars(car_rows: list[list[float]]) -> tuple[SceneCar, ...]:
    """SceneCar(int(id), int(lane), s, d, gap, speed, rel_speed) of each row, built by setting
    its slots: the frozen dataclass's __init__ (seven object.__setattr__ calls) cost about
    twice as much, and a frame builds one per car. The same objects (equal, same types)."""
    new = object.__new__
    set_id, set_lane, set_s, set_d, set_gap, set_speed, set_rel = _SCENE_CAR_SETTERS
    cars = []
    for car_id, lane, s, d, gap, speed, rel in car_rows:
        car = new(SceneCar)
        set_id(car, int(car_id))
        set_lane(car, int(lane))
        set_s(car, s)
        set_d(car, d)
        set_gap(car, gap)
        set_speed(car, speed)
        set_rel(car, rel)
        cars.append(car)
    return tuple(cars)


# The slot descriptors' setters of SceneCar's fields, in field order.
_SCENE_CAR_SETTERS = tuple(SceneCar.__dict__[f.name].__set__ for f in fields(SceneCar))


@numba.njit(cache=True)
def _on_road_rows(flat: FloatArray) -> IntArray:
    """Offsets in `flat` (rows of SENSOR_COLUMNS) of the rows whose simulator d is within
    [0, 16] (parked cars sit far off the road)."""
    n = flat.shape[0] // SENSOR_COLUMNS
    kept = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        base = i * SENSOR_COLUMNS
        if 0.0 <= flat[base + 6] <= 16.0:
            kept[m] = base
            m += 1
    return kept[:m]


@numba.njit(cache=True)
def _scene_kernel(
    rows: FloatArray, h: float, max_s: float, ego: FloatArray, flat: FloatArray, range_m: float
) -> FloatArray:
    """The scene's numbers (see `_cars_kernel`), the projections from the simulator's s; an
    empty array when one of them did not converge (`build_scene` then projects in general)."""
    kept = _on_road_rows(flat)
    m = kept.shape[0]
    s = np.empty(m + 1)
    d = np.empty(m + 1)
    # The simulator's s is within a few metres of ours: a good Newton start.
    s[0], d[0], ok = project_point(rows, h, max_s, ego[0], ego[1], ego[2], 2)
    if not ok:
        return np.empty((0, 7))
    for j in range(m):
        base = kept[j]
        s[j + 1], d[j + 1], ok = project_point(
            rows, h, max_s, flat[base + 1], flat[base + 2], flat[base + 5], 2
        )
        if not ok:
            return np.empty((0, 7))
    return _cars_kernel(flat, kept, s, d, ego[3], max_s, range_m)


@numba.njit(cache=True)
def _cars_kernel(
    flat: FloatArray,
    kept: IntArray,
    s: FloatArray,
    d: FloatArray,
    ego_speed: float,
    length: float,
    range_m: float,
) -> FloatArray:
    """(1 + cars, 7): row 0 the ego's (s, d, 0...), then one row per car on our carriageway
    within range_m along the road: (id, lane, s, d, gap, speed, speed - ego_speed). s[0], d[0]
    are the ego's, s[j + 1], d[j + 1] the car at offset kept[j]; the gap is track.wrap_gap of
    s - ego s (the same operations), the speed np.hypot(vx, vy)."""
    m = kept.shape[0]
    out = np.zeros((m + 1, 7))
    ego_s = s[0]
    out[0, 0] = ego_s
    out[0, 1] = d[0]
    half = 0.5 * length
    n = 1
    for j in range(m):
        dj = d[j + 1]
        sj = s[j + 1]
        gap = (sj - ego_s + half) % length - half
        if not (_ROAD_D_MIN_M <= dj <= _ROAD_D_MAX_M) or abs(gap) > range_m:
            continue
        base = kept[j]
        speed = np.hypot(flat[base + 3], flat[base + 4])
        lane = int(dj // LANE_WIDTH_M)  # lane_of(d)
        lane = 0 if lane < 0 else (lane if lane < LANE_COUNT else LANE_COUNT - 1)
        out[n, 0] = flat[base]
        out[n, 1] = lane
        out[n, 2] = sj
        out[n, 3] = dj
        out[n, 4] = gap
        out[n, 5] = speed
        out[n, 6] = speed - ego_speed
        n += 1
    return out[:n]
