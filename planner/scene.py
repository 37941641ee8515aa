"""Scene: one structured, SI-unit snapshot of the road around the ego, built per telemetry frame.

Lanes are numbered 0 (left, next to the centre line) to 2 (right). Gaps are signed distances
along the track from the ego's s to the other car's s, wrapped into [-L/2, L/2) so that a car
just past the start/finish line is still "ahead". Parked (off-road) and far cars are dropped.
`build_scene` makes one from validated telemetry and the track.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields
from itertools import chain
from typing import TYPE_CHECKING

import numpy as np

from planner.frame_kernels import SENSOR_COLUMNS, on_road_rows, scene_kernel, scene_rows

if TYPE_CHECKING:
    from planner.messages import Telemetry
    from planner.track import Track

LANE_WIDTH_M = 4.0
LANE_COUNT = 3
MPH_TO_MPS = 0.44704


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
    road = _road(range_m)
    # The numbers (planner/frame_kernels.py `scene_kernel`), every point projected from the
    # simulator's s, within a few metres of ours.
    out = scene_kernel(track.kernel_rows, track.knot_spacing_m, track.max_s, ego, flat, road)
    if not len(out):
        # A point where Newton from the simulator's s did not converge: the general
        # projection (`to_frenet_lists` redoes it from the nearest sample), then the same
        # numbers (the kernel's source run by the interpreter: a rare frame).
        kept = on_road_rows(flat)
        s_list, d_list = track.to_frenet_lists(
            (telemetry.x_m, *flat[kept + 1].tolist()),
            (telemetry.y_m, *flat[kept + 2].tolist()),
            (telemetry.s_m, *flat[kept + 5].tolist()),
        )
        s_arr, d_arr = np.array(s_list), np.array(d_list)
        out = scene_rows(flat, kept, s_arr, d_arr, ego_speed, track.max_s, road)
    ego_row, *car_rows = out.tolist()
    ego_s, ego_d = ego_row[0], ego_row[1]
    ego_lane = lane_of(ego_d)
    # Scene(...) by its slots' setters, in field order: the frozen __init__'s
    # object.__setattr__ calls cost 2.0 us against 0.5.
    scene = _new(Scene)
    set_s, set_d, set_speed, set_lane, set_target, set_active, set_cars, set_length, set_count = (
        _SCENE_SETTERS
    )
    set_s(scene, ego_s)
    set_d(scene, ego_d)
    set_speed(scene, ego_speed)
    set_lane(scene, ego_lane)
    set_target(scene, ego_lane if target_lane is None else target_lane)
    set_active(scene, lane_change_active)
    set_cars(scene, _scene_cars(car_rows))
    set_length(scene, track.max_s)
    set_count(scene, LANE_COUNT)
    return scene


@functools.lru_cache(maxsize=8)
def _road(range_m: float) -> np.ndarray:
    """scene_kernel's road constants for a scene range, shared by every frame: the kernels
    only read it (left writeable: numba compiles read-only arrays as another type)."""
    return np.array((_ROAD_D_MIN_M, _ROAD_D_MAX_M, range_m, LANE_WIDTH_M, LANE_COUNT), np.float64)


def _scene_cars(car_rows: list[list[float]]) -> tuple[SceneCar, ...]:
    """SceneCar(int(id), int(lane), s, d, gap, speed, rel_speed) of each row: filled as a
    `_SceneCarFill` (plain slot stores), then made a SceneCar. The frozen dataclass's __init__
    (seven object.__setattr__ calls) cost 1.0 us a car, setting its slots through their
    descriptors 0.55, this 0.36; a frame builds one per car. The same objects (equal, same
    types, frozen)."""
    fill, car_type = _SceneCarFill, SceneCar
    cars = []
    for car_id, lane, s, d, gap, speed, rel in car_rows:
        car = fill(int(car_id), int(lane), s, d, gap, speed, rel)
        car.__class__ = car_type  # type: ignore[assignment]
        cars.append(car)
    return tuple(cars)  # type: ignore[arg-type]


@dataclass(slots=True)
class _SceneCarFill:
    """SceneCar's fields in SceneCar's slot layout, not frozen, for `_scene_cars` only: an
    instance becomes a SceneCar by a __class__ assignment, which Python allows between
    classes of the same layout (checked below)."""

    id: int
    lane: int
    s_m: float
    d_m: float
    gap_m: float
    speed_mps: float
    rel_speed_mps: float


if _SceneCarFill.__slots__ != SceneCar.__slots__:  # pragma: no cover - a field was changed
    raise TypeError("_SceneCarFill must declare SceneCar's fields, in SceneCar's order")


# The slot descriptors' setters of Scene's fields, in field order.
_SCENE_SETTERS = tuple(Scene.__dict__[f.name].__set__ for f in fields(Scene))
_new = object.__new__
