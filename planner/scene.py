"""Scene: one structured, SI-unit snapshot of the road around the ego, built per telemetry frame.

Lanes are numbered 0 (left, next to the centre line) to 2 (right). Gaps are signed distances
along the track from the ego's s to the other car's s, wrapped into [-L/2, L/2) so that a car
just past the start/finish line is still "ahead". Parked (off-road) and far cars are dropped.
`build_scene` makes one from validated telemetry and the track.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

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
    rows = [r for r in telemetry.sensor_fusion if 0.0 <= r[6] <= 16.0]
    # Columns id, x, y, vx, vy, s, d as tuples of Python floats (a scene has a few dozen cars
    # at most: plain floats are faster than arrays here, with numpy's bits: Track).
    _, xs, ys, vxs, vys, sim_s, _ = zip(*rows, strict=True) if rows else ((),) * 7
    # The simulator's s is within a few metres of ours: a good Newton start (glitches fall back).
    s_list, d_list = track.to_frenet_lists(
        (telemetry.x_m, *xs), (telemetry.y_m, *ys), (telemetry.s_m, *sim_s)
    )
    ego_s = s_list[0]
    ego_d = d_list[0]
    ego_speed = telemetry.speed_mph * MPH_TO_MPS
    ego_lane = lane_of(ego_d)
    cars: list[SceneCar] = []
    if rows:
        # track.wrap_gap of s - ego_s, element by element (the same operations).
        length = track.max_s
        half = 0.5 * length
        speeds = np.hypot(np.array(vxs), np.array(vys)).tolist()
        for k, row in enumerate(rows):
            d = d_list[k + 1]
            s = s_list[k + 1]
            gap = (s - ego_s + half) % length - half
            if not (_ROAD_D_MIN_M <= d <= _ROAD_D_MAX_M) or abs(gap) > range_m:
                continue
            speed = speeds[k]
            lane = int(d // LANE_WIDTH_M)  # lane_of(d), inlined (a call per car per frame)
            lane = 0 if lane < 0 else (lane if lane < LANE_COUNT else LANE_COUNT - 1)
            # Positional: SceneCar(id, lane, s_m, d_m, gap_m, speed_mps, rel_speed_mps).
            cars.append(SceneCar(int(row[0]), lane, s, d, gap, speed, speed - ego_speed))
    return Scene(
        ego_s_m=ego_s,
        ego_d_m=ego_d,
        ego_speed_mps=ego_speed,
        ego_lane=ego_lane,
        target_lane=ego_lane if target_lane is None else target_lane,
        lane_change_active=lane_change_active,
        cars=tuple(cars),
        track_length_m=track.max_s,
    )
