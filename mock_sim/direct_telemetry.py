"""`World.telemetry_direct`'s builder: the wire's decoded values with the work per frame
proportional to what changed since the previous frame.

What is kept between frames, an invisible cache (an answer is a function of its inputs
alone, so a frame built with it equals one built from scratch, whatever happened between):
the closest waypoint of the ego and of every car, as a hint for an exact search, and every
car's Frenet answer for its last position (mock_sim.fusion_frenet). Every number of a frame,
path included, is rounded to the wire's digits in one compiled pass (wire_fast).

Reference: `World.telemetry` (print, then parse); tests/mock_sim/test_telemetry_direct.py
holds the two equal, bit for bit, over arbitrary states and over random control sequences.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from mock_sim import frenet
from mock_sim.fusion_frenet import CarFrenet, NearestWaypoints
from mock_sim.track import Track
from mock_sim.wire_fast import frame_f32_kernel, frame_wire_kernel, wire_numbers_f32

if TYPE_CHECKING:
    from mock_sim.world import World

MPS_TO_MPH = 2.23693629

# One NearestWaypoints per track (its table costs a few ms; tracks are immutable and cached).
_NEAREST: dict[int, tuple[Track, NearestWaypoints]] = {}


def nearest_waypoints(track: Track) -> NearestWaypoints:
    found = _NEAREST.get(id(track))
    if found is None or found[0] is not track:
        found = (track, NearestWaypoints(track))
        _NEAREST[id(track)] = found
    return found[1]


class FrameValues(NamedTuple):
    """One frame's wire values, for in-process readers that build their own objects: every
    value a float, in this order: x, y, yaw (degrees), speed (mph), s, d, end_path_s,
    end_path_d; then the n_cars cars' x, y, vx, vy, s, d, each as a column of n_cars values (the
    car with sensor id i at place i); then the path's n_path x values and its n_path y values.
    `array` holds the same numbers as float64 (what `values` was listed from)."""

    array: np.ndarray
    values: list[float]
    n_cars: int
    n_path: int


class DirectTelemetry:
    """Builds the telemetry object of one World (see the module docstring)."""

    def __init__(self, track: Track, n_cars: int) -> None:
        self.track = track
        self.nearest = nearest_waypoints(track)
        self.cars = CarFrenet(track, self.nearest, n_cars)
        self.n_cars = n_cars

    @property
    def usable(self) -> bool:
        return self.cars.usable

    def numbers(self, w: World) -> tuple[np.ndarray, list[float | str], int, bool]:
        """(the frame's numbers as computed, as the wire's values, the path's length, whether
        every value is a plain float), in the order of `FrameValues`. Where one is not (a
        number beyond the wire's exact range: never seen in a lap), the values hold the
        printer's strings and the array is not to be read."""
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
        yaw_deg = math.degrees(w.yaw_rad) % 360.0
        scalars = (x, y, yaw_deg, w.speed_mps * MPS_TO_MPH, s, d, end_s, end_d)
        n_path = len(left_x)
        kept = w.path_values_of()
        if kept is not None:
            path, x_at, y_at = kept[0], kept[1] + i, kept[2] + i
        else:  # path lists set from outside World.apply_control
            path, x_at, y_at = np.array(left_x + left_y, dtype=np.float64), 0, n_path
        # Every number of the frame in one compiled pass (wire_fast.frame_wire_kernel): the
        # velocities, the float32 casts, the Frenet's nan_to_num and the wire's rounding.
        cars = (car_x, car_y, tr.v, tr.j_next, tr.ux, tr.uy, tr.ux2, tr.uy2, car_s, car_d)
        args = (scalars, cars, path, x_at, y_at, n_path)
        out, n_bad = frame_wire_kernel(*args)
        # A value beyond the wire's exact range (never seen in a lap): the printer's rule.
        v = wire_numbers_f32(frame_f32_kernel(*args)) if n_bad else out.tolist()
        return out, v, n_path, not n_bad

    def build(self, w: World) -> dict[str, Any]:
        _, v, n_path, _ = self.numbers(w)
        n = self.n_cars
        path_at = 8 + 6 * n
        rows = map(
            list,
            zip(
                range(n),
                v[8 : 8 + n],
                v[8 + n : 8 + 2 * n],
                v[8 + 2 * n : 8 + 3 * n],
                v[8 + 3 * n : 8 + 4 * n],
                v[8 + 4 * n : 8 + 5 * n],
                v[8 + 5 * n : path_at],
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
            "previous_path_x": v[path_at : path_at + n_path],
            "previous_path_y": v[path_at + n_path :],
            "end_path_s": v[6],
            "end_path_d": v[7],
            "sensor_fusion": list(rows),
        }
