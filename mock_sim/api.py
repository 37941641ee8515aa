"""In-process API over the same pure world step the websocket client drives.

Invariant: the same seed and the same controls give the same world, tick for tick, whether the
controls come through this API or through the wire (the client calls exactly these methods).
Incidents are counted as events (rising edges of each flag) and summarised per lap.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mock_sim.direct_telemetry import FrameValues
from mock_sim.monitors import INCIDENT_NAMES, MPS_TO_MPH
from mock_sim.track import Track, load_track
from mock_sim.traffic import TrafficConfig, traffic_config
from mock_sim.world import DT_S, World


class MockSim:
    """A headless Udacity Term 3 simulator world.

    `traffic` is a profile name ("udacity", "dense") or a TrafficConfig; `n_cars` overrides the
    profile's car count; `start` overrides where traffic starts ("parked" or "scattered").
    """

    def __init__(
        self,
        map_path: Path | str | None = None,
        traffic: str | TrafficConfig = "udacity",
        seed: int = 0,
        *,
        n_cars: int | None = None,
        start: str | None = None,
    ) -> None:
        self.track: Track = load_track(map_path)
        config = traffic_config(traffic, n_cars)
        if start is not None:
            if start not in ("parked", "scattered"):
                raise ValueError(f"start must be 'parked' or 'scattered', got {start!r}")
            config = TrafficConfig(**{**config.__dict__, "start": start})
        self.config = config
        self.seed = seed
        self.world = World(self.track, config, seed)
        self._lap_start = self._snapshot()
        self.laps_completed = 0
        self._collision_checked = 0

    # -- lifecycle --------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> None:
        """Back to the start state; a new seed reseeds the world's Generator."""
        if seed is not None:
            self.seed = seed
        self.world.reset(self.seed)
        self._lap_start = self._snapshot()
        self.laps_completed = 0
        self._collision_checked = 0

    # -- the three simulator operations -----------------------------------------------------

    def telemetry(self) -> dict[str, Any]:
        """The data-telemetry object exactly as the wire would carry it, JSON-decoded."""
        return self.world.telemetry()

    def telemetry_direct(self) -> dict[str, Any]:
        """`telemetry()` with the same values built without the text round trip (floats; NaN
        and infinities as the wire's strings). What in-process drivers use; the wire path stays
        the reference (tests/mock_sim/test_telemetry_direct.py holds them equal)."""
        return self.world.telemetry_direct()

    def frame_values(self) -> FrameValues | None:
        """The numbers of `telemetry_direct` as one flat list of floats (mock_sim's
        `FrameValues`: the layout is in its docstring), for in-process readers that build
        their own telemetry objects; None where only `telemetry_direct` can say the frame
        (a NaN or infinite value, or an unusual track)."""
        return self.world.frame_values()

    def path_head(self) -> tuple[int, float, float] | None:
        """(previous_path's length, its first x, its first y) as this frame's telemetry gives
        them, without building the frame; None when the path is empty or that point is not a
        plain float on the wire."""
        return self.world.path_head()

    def telemetry_frame(self) -> str:
        """The data-telemetry frame text, `42["telemetry",{...}]`."""
        return self.world.telemetry_frame()

    def apply_control(self, next_x: Sequence[float], next_y: Sequence[float]) -> None:
        """Apply a path with the simulator's closest-point trimming (PROTOCOL.md §4)."""
        self.world.apply_control(next_x, next_y)

    def resend_path_left(self) -> None:
        """`apply_control` of the path left with the values it was sent as, without parsing
        them again (what a planner's held frame answers)."""
        self.world.resend_path_left()

    def advance(self, ticks: int, on_tick: Callable[[World], None] | None = None) -> None:
        """Run `ticks` physics steps of 0.02 s."""
        if ticks < 0:
            raise ValueError(f"ticks must be >= 0, got {ticks}")
        self.world.advance(ticks, on_tick)

    # -- ground truth -----------------------------------------------------------------------

    @property
    def ticks(self) -> int:
        return self.world.ticks

    @property
    def sim_time_s(self) -> float:
        return self.world.ticks * DT_S

    @property
    def distance_m(self) -> float:
        return self.world.distance_m

    @property
    def lap_completed(self) -> bool:
        """The ego has driven one full loop (unwrapped s) since the current lap began."""
        return self.world.progress_s >= self.track.max_s

    @property
    def collisions(self) -> int:
        """Collision events (rising edges of contact) since reset."""
        return self.world.monitor.counts["collision"]

    @property
    def incident_flags(self) -> dict[str, bool]:
        """The five monitor flags at the last tick."""
        return self.world.incident_flags()

    def incident_counts(self) -> dict[str, int]:
        """Rising edges of each flag since reset."""
        return self.world.incident_counts()

    def ego_collided_since_last_check(self) -> bool:
        """Whether a new collision event happened since the previous call."""
        now = self.collisions
        new = now > self._collision_checked
        self._collision_checked = now
        return new

    def ego_state(self) -> dict[str, float]:
        return self.world.ego_state()

    def monitor_values(self) -> dict[str, float]:
        """Latest and peak monitored acceleration (m/s^2) and jerk (m/s^3)."""
        m = self.world.monitor
        return {
            "accel_mps2": m.last_accel,
            "jerk_mps3": m.last_jerk,
            "max_accel_mps2": m.max_accel_seen,
            "max_abs_jerk_mps3": m.max_jerk_seen,
        }

    # -- laps -------------------------------------------------------------------------------

    def _snapshot(self) -> dict[str, Any]:
        w = self.world
        return {
            "ticks": w.ticks,
            "distance_m": w.distance_m,
            "lane_changes": w.lane_changes,
            "counts": w.incident_counts(),
        }

    def lap_summary(self) -> dict[str, Any]:
        """Summary of the current lap (since reset or the last begin_lap)."""
        w, start = self.world, self._lap_start
        ticks = w.ticks - start["ticks"]
        sim_time = ticks * DT_S
        distance = w.distance_m - start["distance_m"]
        counts = w.incident_counts()
        incidents = {name: counts[name] - start["counts"][name] for name in INCIDENT_NAMES}
        return {
            "avg_speed_mph": (distance / sim_time * MPS_TO_MPH) if sim_time > 0 else 0.0,
            "lane_changes": w.lane_changes - start["lane_changes"],
            "distance_m": distance,
            "sim_time_s": sim_time,
            "completed_lap": self.lap_completed,
            "collisions": incidents["collision"],
            "incidents": incidents,
        }

    def begin_lap(self) -> dict[str, Any]:
        """Close the current lap: returns its summary and starts counting the next one."""
        summary = self.lap_summary()
        if self.lap_completed:
            self.laps_completed += 1
            self.world.progress_s -= self.track.max_s
        self._lap_start = self._snapshot()
        return summary
