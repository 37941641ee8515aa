"""One simulated world: the ego's perfect controller (PROTOCOL.md §4), traffic, monitors.

Invariant: `tick()` is one 0.02 s FixedUpdate: the ego moves to its next path point (never to
the last one), traffic steps, then the ego monitors sample. Frenet and telemetry are computed
only when asked for. Everything random comes from the one numpy Generator given at reset.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np

from mock_sim import frenet, wire
from mock_sim.control_parse import parse_and_trim, trim_start_at
from mock_sim.direct_telemetry import DirectTelemetry, FrameValues
from mock_sim.monitors import (
    CAR_LENGTH_M,
    INCIDENT_NAMES,
    EgoMonitor,
    apart_across,
    car_corners,
    corners_overlap,
)
from mock_sim.track import Track
from mock_sim.traffic import SENSE_TICKS, Traffic, TrafficConfig
from mock_sim.traffic_config import SLACK_M
from mock_sim.wire_fast import wire_number, wire_pair_kernel

DT_S = 0.02
MPS_TO_MPH = 2.23693629
# Centres closer than this may touch (2 x half-diagonal of the box plus both 0.157 m offsets).
_BROAD_PHASE_M = 2.0 * math.hypot(CAR_LENGTH_M / 2.0, 2.43 / 2.0) + 0.4
_SLACK_SQ_M2 = SLACK_M * SLACK_M  # Traffic.cars_within's test for a stale candidate list

# Departure from PROTOCOL.md §4 (yaw = bearing from the old position to the next point), for a
# physical world: over a chord shorter than this the bearing is the wire's 7-digit rounding
# (1 mm at map coordinates), or atan2(0, 0) = 0 for a car at rest, and the ego's box would spin
# in place (dense lap 1008036: at rest in lane 1 facing 135 degrees, the box turned to 0 and a
# car passing in lane 0 touched it). The car keeps its heading instead.
MIN_HEADING_CHORD_M = 0.01
_MIN_HEADING_CHORD_SQ_M2 = MIN_HEADING_CHORD_M * MIN_HEADING_CHORD_M

# The settled band of each lane (World._lane_of).
_LANE_BANDS = ((0.8, 3.2), (4.8, 7.2), (8.8, 11.2))

# Module-level names for the per-tick calls (one dict lookup each instead of two).
_atan2, _hypot, _isfinite = math.atan2, math.hypot, math.isfinite
_closest_and_frenet = frenet.closest_and_frenet


class World:
    """Ego + traffic + monitors on one track."""

    def __init__(self, track: Track, traffic: TrafficConfig, seed: int) -> None:
        self.track = track
        self.traffic_config = traffic
        self._direct: DirectTelemetry | None = None  # telemetry_direct's caches, made on use
        self.reset(seed)

    def reset(self, seed: int) -> None:
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        t = self.track
        self.ticks = 0
        self.x = float(np.float32(t.start_x))
        self.y = float(np.float32(t.start_y))
        self.yaw_rad = 0.0  # the scene's fixed start heading (+x)
        self.speed_mps = 0.0
        self.path_x: list[float] = []
        self.path_y: list[float] = []
        self.path_i = 0  # index of the next point to drive in path_x/path_y
        # The parsed control beside its lists (x values then y values, float64, with where
        # path_x starts in it), for telemetry_direct; valid while path_x and path_y are the
        # lists made with it (`path_values_of`).
        self._path_values: tuple[np.ndarray, int, int, list[float], list[float]] | None = None
        self.wp = frenet.closest_waypoint(t, self.x, self.y)
        self.s, self.d = frenet.frenet_from_waypoint(t, self.x, self.y, self.wp)
        # The latest ego Frenet computed (x, y, waypoint, s, d): frenet_from_waypoint's answer
        # for that point and waypoint, which telemetry_direct reuses where they are its own.
        self.ego_frenet = (self.x, self.y, self.wp, self.s, self.d)
        self.traffic = Traffic(t, self.traffic_config, self.rng)
        if self.traffic_config.start == "scattered":
            self.traffic.scatter(self.s, self.d)
        self.monitor = EgoMonitor()
        self.progress_s = 0.0  # unwrapped s driven since the lap began
        self.distance_m = 0.0
        self.lane = self._lane_of(self.d, default=1)
        self.lane_changes = 0
        self.collided_latch = False
        self.last_collider: int | None = None  # the traffic car of the latest contact
        self.controls_applied = 0
        self.path_exhausted_ticks = 0

    # -- control ----------------------------------------------------------------------------

    def apply_control(self, next_x: Sequence[float], next_y: Sequence[float]) -> None:
        """setControlPath with the closest-point trimming (§4). Values become float32 after a
        7-significant-digit round trip, as the simulator stores them (wire.parse_control_floats,
        in mock_sim.control_parse's lean form)."""
        n = len(next_x)
        if len(next_y) < n:
            raise ValueError(f"next_y has {len(next_y)} values for {n} in next_x")
        if n == 0:
            self.path_x, self.path_y, self.path_i = [], [], 0
            self.controls_applied += 1
            return
        # Drop 0..best-1 and the closest point itself; keep all when point 0 is ahead of the car
        # ("behind path": closest is point 0 at a distance > 0): mock_sim.control_parse.
        parsed = parse_and_trim([*next_x, *next_y[:n]], n, self.x, self.y)
        if parsed is None:
            raise ValueError("control values must be finite numbers")
        array, start = parsed
        self.path_x = array[start:n].tolist()
        self.path_y = array[n + start :].tolist()
        self.path_i = 0
        self._path_values = (array, start, n + start, self.path_x, self.path_y)
        self.controls_applied += 1

    def resend_path_left(self) -> None:
        """`apply_control` of the path left, re-sent as the values it was sent as (the answer
        to a frame a planner holds: agent/rollout.py): the same closest-point trim, over the
        values parsed from them when they came, so they are not parsed again (a value's parse
        depends on that value alone). Raises ValueError when the path left was not made by
        `apply_control`."""
        kept = self.path_values_of()
        if kept is None:
            raise ValueError("the path left was not set by apply_control: send it instead")
        i = self.path_i
        n = len(self.path_x) - i
        if n == 0:
            self.apply_control([], [])
            return
        values, x_at, y_at = kept
        start = i + trim_start_at(values, x_at + i, y_at + i, n, self.x, self.y)
        self.path_x = self.path_x[start:]
        self.path_y = self.path_y[start:]
        self.path_i = 0
        self._path_values = (values, x_at + start, y_at + start, self.path_x, self.path_y)
        self.controls_applied += 1

    def path_values_of(self) -> tuple[np.ndarray, int, int] | None:
        """(values, where path_x starts, where path_y starts) in the parsed control the path
        lists were made from, or None when they were set otherwise (tests set them)."""
        kept = self._path_values
        if kept is None or kept[3] is not self.path_x or kept[4] is not self.path_y:
            return None
        return kept[0], kept[1], kept[2]

    # -- stepping ---------------------------------------------------------------------------

    def advance(self, ticks: int, on_tick: Callable[[World], None] | None = None) -> None:
        tick = self.tick
        if on_tick is None:
            for _ in range(ticks):
                tick()
            return
        for _ in range(ticks):
            tick()
            on_tick(self)

    def tick(self) -> None:
        # Hot path: attributes are read into locals once (plain floats and lists throughout).
        t = self.track
        traffic = self.traffic
        ticks = self.ticks
        x, y = self.x, self.y
        if ticks >= traffic.next_check_tick:
            traffic.spawn_check(ticks, x, y, self.wp, self.s, self.d, self.speed_mps)
        # Ego: perfect_controller.FixedUpdate.
        path_x = self.path_x
        i = self.path_i
        remaining = len(path_x) - i
        if remaining >= 2:
            path_y = self.path_y
            nx, ny = path_x[i], path_y[i]
            hx, hy = path_x[i + 1] - x, path_y[i + 1] - y
            if hx * hx + hy * hy >= _MIN_HEADING_CHORD_SQ_M2:
                self.yaw_rad = _atan2(hy, hx)
            step = _hypot(nx - x, ny - y)
            speed = step / DT_S
            self.distance_m += step
            self.x, self.y = x, y = nx, ny
            self.path_i = i + 1
        else:
            if remaining == 1:
                self.path_i = i + 1  # the last point is dropped, never driven to
            else:
                self.path_exhausted_ticks += 1
            speed = 0.0
        self.speed_mps = speed
        # Ego Frenet (CarAIControl on the ego), for the lane monitor and lap progress.
        self.wp, s, d = wp_sd = _closest_and_frenet(t, x, y, self.wp)
        self.ego_frenet = (x, y, *wp_sd)
        if _isfinite(s):
            ds = s - self.s
            half = t.max_s / 2.0
            if ds > half:
                ds -= t.max_s
            elif ds < -half:
                ds += t.max_s
            self.progress_s += ds
            self.s, self.d = s, d
        else:
            s, d = self.s, self.d
        lo_d, hi_d = _LANE_BANDS[self.lane]
        if not lo_d <= d <= hi_d:  # inside its own lane's band nothing can change
            self._track_lane(d)
        # Traffic: CarAIControl.FixedUpdate of every car.
        if ticks % SENSE_TICKS == 0:
            traffic.sense(ticks, x, y, speed, s, d)
        # Traffic.step, its usual tick inlined (the next column of the current plan, no
        # replan, no commit); any other tick goes through step itself.
        j = traffic.plan_j + 1
        if j >= traffic.plan_len - 1 or ticks != traffic.plan_start + j:
            traffic.step(ticks)
        else:
            traffic.plan_j = traffic._col = j
        # No candidate car for this plan, and the ego still within the slack of where they
        # were found: cars_within would return [] and change nothing (most ticks).
        ref = traffic.candidates_ref
        if (
            ref is None
            or traffic.candidate_list
            or (ref[0] - x) ** 2 + (ref[1] - y) ** 2 > _SLACK_SQ_M2
        ):
            collider = self._colliding_car()
        else:
            collider = None
        collided = collider is not None
        if collided:
            self.collided_latch = True
            self.last_collider = collider
        self.monitor.update(x, y, speed, d, collided)
        self.ticks = ticks + 1

    def _colliding_car(self) -> int | None:
        """The first traffic car whose box overlaps the ego's now, or None."""
        tr = self.traffic
        near = tr.cars_within(self.x, self.y, _BROAD_PHASE_M)
        if not near:
            return None
        x, y, yaw = self.x, self.y, self.yaw_rad
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        ego_box: tuple[float, ...] = ()
        j_next = tr.j_next
        for i, cx, cy in near:
            if j_next[i]:
                ux, uy = float(tr.ux2[i]), float(tr.uy2[i])
            else:
                ux, uy = float(tr.ux[i]), float(tr.uy[i])
            if apart_across(x, y, cos_yaw, sin_yaw, cx, cy, ux, uy):
                continue  # corners_overlap would say so too, at a multiple of the cost
            if not ego_box:
                ego_box = car_corners(x, y, yaw)
            if corners_overlap(ego_box, car_corners(cx, cy, math.atan2(uy, ux))):
                return int(i)
        return None

    @staticmethod
    def _lane_of(d: float, default: int) -> int:
        if 0.8 <= d <= 3.2:
            return 0
        if 4.8 <= d <= 7.2:
            return 1
        if 8.8 <= d <= 11.2:
            return 2
        return default

    def _track_lane(self, d: float) -> None:
        # A lane change counts when the ego settles inside another lane (outside the straddle
        # bands), so weaving on a lane line is not counted twice.
        lane = self._lane_of(d, self.lane)
        if lane != self.lane:
            self.lane_changes += 1
            self.lane = lane

    # -- telemetry --------------------------------------------------------------------------

    def _telemetry_numbers(self) -> tuple[list[float], np.ndarray, np.ndarray, np.ndarray]:
        """The numbers of one frame before printing: the 8 scalars (x, y, yaw, speed, s, d,
        end_path_s, end_path_d), the path left (float32) and the sensor rows x y vx vy s d."""
        t = self.track
        tr = self.traffic
        px = np.array(self.path_x[self.path_i :], dtype=np.float32)
        py = np.array(self.path_y[self.path_i :], dtype=np.float32)
        wp = frenet.closest_waypoint(t, self.x, self.y)  # the ego's, for both projections
        if px.size:
            end_s, end_d = frenet.frenet_from_waypoint(t, float(px[-1]), float(py[-1]), wp)
        else:
            end_s, end_d = 0.0, 0.0
        s, d = frenet.frenet_from_waypoint(t, self.x, self.y, wp)
        car_s, car_d = frenet.frenet_many(t, tr.x, tr.y, tr.x, tr.y)
        if not (np.isfinite(car_s).all() and np.isfinite(car_d).all()):  # rare: skip the copies
            car_s = np.nan_to_num(car_s, nan=0.0)
            car_d = np.nan_to_num(car_d, nan=0.0)
        vx, vy = tr.velocities()
        fusion = np.stack([tr.x, tr.y, vx, vy, car_s, car_d], axis=1)
        yaw_deg = math.degrees(self.yaw_rad) % 360.0
        scalars = [self.x, self.y, yaw_deg, self.speed_mps * MPS_TO_MPH, s, d, end_s, end_d]
        return scalars, px, py, fusion

    def telemetry_frame(self) -> str:
        """The data telemetry frame exactly as the simulator prints it."""
        (x, y, yaw_deg, speed_mph, s, d, end_s, end_d), px, py, fusion = self._telemetry_numbers()
        return wire.encode_telemetry(x, y, yaw_deg, speed_mph, s, d, px, py, end_s, end_d, fusion)

    def telemetry(self) -> dict[str, Any]:
        """The telemetry object as a server gets it after JSON decoding (the reference)."""
        frame = self.telemetry_frame()
        decoded: dict[str, Any] = json.loads(frame[2:])[1]
        return decoded

    def frame_values(self) -> FrameValues | None:
        """This frame's wire values as floats in one flat list (`FrameValues`), the same
        numbers `telemetry_direct` gives; None where the frame holds a value that is not a
        plain float (the wire's "NaN" and infinity strings), or on a track with a zero-length
        segment: then `telemetry_direct` is the way."""
        direct = self._direct_telemetry()
        if not direct.usable:
            return None
        array, values, n_path, exact = direct.numbers(self)
        if not exact:
            return None
        return FrameValues(array, cast("list[float]", values), direct.n_cars, n_path)

    def path_head(self) -> tuple[int, float, float] | None:
        """previous_path's length and first point as this frame's telemetry gives them
        (float32, then the wire's 7 digits), without building the frame: all that a frame
        the planner holds reads (agent/rollout.py). None when the path is empty or its first
        point is not a plain float on the wire."""
        i = self.path_i
        n_prev = len(self.path_x) - i
        if n_prev <= 0:
            return None
        x, y, exact = wire_pair_kernel(self.path_x[i], self.path_y[i])
        if exact:
            return n_prev, x, y
        wire_x, wire_y = wire_number(self.path_x[i]), wire_number(self.path_y[i])
        if isinstance(wire_x, str) or isinstance(wire_y, str):
            return None
        return n_prev, wire_x, wire_y

    def _direct_telemetry(self) -> DirectTelemetry:
        direct = self._direct
        if direct is None:
            direct = self._direct = DirectTelemetry(self.track, self.traffic_config.n_cars)
        return direct

    def telemetry_direct(self) -> dict[str, Any]:
        """`telemetry()` without printing and parsing: the same values, built directly.

        Every number is what the JSON decoder gets from the printed frame (float32, then 7
        significant digits: `wire.wire_numbers`), as a float (integral ones too; -0 as 0.0);
        sensor ids are ints; NaN and infinities are the wire's strings. Built by
        mock_sim.direct_telemetry (work per frame proportional to what changed), or, on a
        track with a zero-length segment, by `_telemetry_direct_numpy`.
        """
        direct = self._direct_telemetry()
        if direct.usable:
            return direct.build(self)
        return self._telemetry_direct_numpy()

    def _telemetry_direct_numpy(self) -> dict[str, Any]:
        """telemetry_direct from `_telemetry_numbers` and one `wire.wire_numbers` call."""
        scalars, px, py, fusion = self._telemetry_numbers()
        n, rows = px.size, fusion.shape[0]
        values = wire.wire_numbers(np.concatenate([scalars, px, py, fusion.ravel()]))
        x, y, yaw, speed, s, d, end_s, end_d = values[:8]
        flat = values[8 + 2 * n :]
        return {
            "x": x,
            "y": y,
            "yaw": yaw,
            "speed": speed,
            "s": s,
            "d": d,
            "previous_path_x": values[8 : 8 + n],
            "previous_path_y": values[8 + n : 8 + 2 * n],
            "end_path_s": end_s,
            "end_path_d": end_d,
            "sensor_fusion": [[i, *flat[6 * i : 6 * i + 6]] for i in range(rows)],
        }

    # -- ground truth -----------------------------------------------------------------------

    def incident_flags(self) -> dict[str, bool]:
        return self.monitor.flags.as_dict()

    def incident_counts(self) -> dict[str, int]:
        return {name: self.monitor.counts[name] for name in INCIDENT_NAMES}

    def ego_state(self) -> dict[str, float]:
        return {
            "x_m": self.x,
            "y_m": self.y,
            "yaw_rad": self.yaw_rad,
            "speed_mps": self.speed_mps,
            "s_m": self.s,
            "d_m": self.d,
            "lane": float(self.lane),
        }

    def traffic_state(self) -> list[dict[str, float]]:
        tr = self.traffic
        vx, vy = tr.velocities()
        return [
            {
                "id": int(i),
                "x_m": round(float(tr.x[i]), 3),
                "y_m": round(float(tr.y[i]), 3),
                "vx_mps": round(float(vx[i]), 3),
                "vy_mps": round(float(vy[i]), 3),
                "lat_m": round(float(tr.lat[i]), 3),
            }
            for i in np.flatnonzero(tr.active)
        ]
