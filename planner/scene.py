"""Scene: one structured, SI-unit snapshot of the road around the ego, built per telemetry frame.

Lanes are numbered 0 (left, next to the centre line) to 2 (right). Gaps are signed distances
along the track from the ego's s to the other car's s, wrapped into [-L/2, L/2) so that a car
just past the start/finish line is still "ahead". Parked (off-road) and far cars are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

LANE_WIDTH_M = 4.0
LANE_COUNT = 3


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
