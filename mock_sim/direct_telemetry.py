"""`World.telemetry_direct`'s builder: the wire's decoded values with the work per frame
proportional to what changed since the previous frame.

What is kept between frames, each an invisible cache (an answer is a function of its inputs
alone, so a frame built with them equals one built from scratch, whatever happened between):
- the wire value of every path point, by value (`_path_memo`): a point re-sent frame after
  frame is rounded to the wire's digits once;
- the closest waypoint of the ego and of every car, as a hint for an exact search, and every
  car's Frenet answer for its last position (mock_sim.fusion_frenet).

Reference: `World.telemetry` (print, then parse); tests/mock_sim/test_telemetry_direct.py
holds the two equal, bit for bit, over arbitrary states and over random control sequences.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from mock_sim import frenet
from mock_sim.fusion_frenet import CarFrenet, NearestWaypoints
from mock_sim.track import Track
from mock_sim.wire_fast import wire_number, wire_numbers_f32

if TYPE_CHECKING:
    from mock_sim.world import World

MPS_TO_MPH = 2.23693629
_MEMO_SLACK = 256  # the path memo is dropped once it holds this many more values than a path

# One NearestWaypoints per track (its table costs a few ms; tracks are immutable and cached).
_NEAREST: dict[int, tuple[Track, NearestWaypoints]] = {}


def nearest_waypoints(track: Track) -> NearestWaypoints:
    found = _NEAREST.get(id(track))
    if found is None or found[0] is not track:
        found = (track, NearestWaypoints(track))
        _NEAREST[id(track)] = found
    return found[1]


class DirectTelemetry:
    """Builds the telemetry object of one World (see the module docstring)."""

    def __init__(self, track: Track, n_cars: int) -> None:
        self.track = track
        self.nearest = nearest_waypoints(track)
        self.cars = CarFrenet(track, self.nearest, n_cars)
        self.n_cars = n_cars
        self._path_memo: dict[float, float | str] = {}

    @property
    def usable(self) -> bool:
        return self.cars.usable

    def _path_wire(self, values: list[float]) -> list[float | str]:
        """wire.wire_numbers(values), through the memo."""
        memo = self._path_memo
        if len(memo) > len(values) + _MEMO_SLACK:
            memo.clear()
        # New points (usually the last few); 0.0 and -0.0 share a key, as they share a value.
        for value in set(values).difference(memo):
            memo[value] = wire_number(value)
        return list(map(memo.__getitem__, values))

    def build(self, w: World) -> dict[str, Any]:
        t = self.track
        tr = w.traffic
        x, y = w.x, w.y
        i = w.path_i
        left_x, left_y = w.path_x[i:], w.path_y[i:]
        c = self.nearest.closest(x, y, w.wp)  # the ego's waypoint, for both projections
        if left_x:
            # float32 of the last point, as the reference's float32 path array holds it.
            end_s, end_d = frenet.frenet_from_waypoint(
                t, float(np.float32(left_x[-1])), float(np.float32(left_y[-1])), c
            )
        else:
            end_s, end_d = 0.0, 0.0
        s, d = frenet.frenet_from_waypoint(t, x, y, c)
        car_x, car_y = tr.x, tr.y
        car_s, car_d = self.cars.frenet(car_x, car_y)
        vel = tr.velocity_rows()
        yaw_deg = math.degrees(w.yaw_rad) % 360.0
        scalars = (x, y, yaw_deg, w.speed_mps * MPS_TO_MPH, s, d, end_s, end_d)
        columns = (scalars, car_x, car_y, vel[0], vel[1], car_s, car_d)
        buf = np.concatenate(columns, dtype=np.float32)
        n = self.n_cars
        frenet_part = buf[8 + 4 * n :]
        if not np.isfinite(frenet_part).all():  # rare: as the reference, NaN 0, inf the max
            frenet_part[:] = np.nan_to_num(frenet_part, nan=0.0)
        v = wire_numbers_f32(buf)
        rows = map(
            list,
            zip(
                range(n),
                v[8 : 8 + n],
                v[8 + n : 8 + 2 * n],
                v[8 + 2 * n : 8 + 3 * n],
                v[8 + 3 * n : 8 + 4 * n],
                v[8 + 4 * n : 8 + 5 * n],
                v[8 + 5 * n :],
                strict=True,
            ),
        )
        return {
            "x": v[0],
            "y": v[1],
            "yaw": v[2],
            "speed": v[3],
            "s": v[4],
            "d": v[5],
            "previous_path_x": self._path_wire(left_x),
            "previous_path_y": self._path_wire(left_y),
            "end_path_s": v[6],
            "end_path_d": v[7],
            "sensor_fusion": list(rows),
        }
