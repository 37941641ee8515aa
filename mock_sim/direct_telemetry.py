"""`World.telemetry_direct`'s builder: the wire's decoded values with the work per frame
proportional to what changed since the previous frame.

What is kept between frames, an invisible cache (an answer is a function of its inputs
alone, so a frame built with it equals one built from scratch, whatever happened between):
the closest waypoint of the ego and of every car, as a hint for an exact search, and every
car's Frenet answer for its last position (mock_sim.fusion_frenet). The cars' Frenet and every
number of a frame, path included, rounded to the wire's digits, come from one compiled call
(mock_sim.frame_kernel).

Reference: `World.telemetry` (print, then parse); tests/mock_sim/test_telemetry_direct.py
holds the two equal, bit for bit, over arbitrary states and over random control sequences.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from mock_sim import frenet
from mock_sim.frame_kernel import frame_kernel
from mock_sim.fusion_frenet import CarFrenet, NearestWaypoints
from mock_sim.track import Track
from mock_sim.wire_fast import frame_f32_kernel, wire_numbers_f32

if TYPE_CHECKING:
    from mock_sim.traffic import Traffic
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
        # Where the frame's numbers are (mock_sim.wire_fast._frame_f32's order): 8 scalars,
        # then per car the columns x, y, vx, vy, s, d, then the path's x and y.
        self._columns = tuple(8 + k * n_cars for k in range(6))
        self._path_at = 8 + 6 * n_cars
        self._ids = range(n_cars)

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
        path_x, path_y = w.path_x, w.path_y
        c = self.nearest.closest(x, y, w.wp)  # the ego's waypoint, for both projections
        n_path = max(len(path_x) - i, 0)  # the path left: path_x[i:]
        kept = w.path_values_of()
        # The last point as the reference's float32 path array holds it.
        if kept is not None:  # a parsed control: its lists are as long, float32 values
            path, x_at, y_at = kept[0], kept[1] + i, kept[2] + i
            end = (path_x[-1], path_y[-1]) if n_path else None
        else:  # path lists set from outside World.apply_control: cast
            left_x, left_y = path_x[i:], path_y[i:]
            path, x_at, y_at = np.array(left_x + left_y, dtype=np.float64), 0, n_path
            end = (float(np.float32(left_x[-1])), float(np.float32(left_y[-1]))) if n_path else None
        # The ego's own Frenet: the tick's where it was for this point and waypoint (the
        # same function of them: frenet.closest_and_frenet), else computed here.
        fx, fy, fc, s, d = w.ego_frenet
        if not (fc == c and fx is x and fy is y):  # the same float objects: the same point
            s, d = frenet.frenet_from_waypoint(t, x, y, c)
        if end is None:
            end_s, end_d = 0.0, 0.0
        else:
            end_s, end_d = frenet.frenet_from_waypoint(t, end[0], end[1], c)
        yaw_deg = math.degrees(w.yaw_rad) % 360.0
        scalars = (x, y, yaw_deg, w.speed_mps * MPS_TO_MPH, s, d, end_s, end_d)
        # Every number of the frame in one compiled pass (mock_sim.frame_kernel): the cars'
        # Frenet, the velocities, the float32 casts, the Frenet's nan_to_num and the wire's
        # rounding.
        out, n_bad = frame_kernel(
            scalars, *tr.frame_arrays(), *self.cars.kernel_args, path, x_at, y_at, n_path
        )
        # A value beyond the wire's exact range (never seen in a lap): the printer's rule.
        v = self._inexact_numbers(tr, scalars, path, x_at, y_at, n_path) if n_bad else out.tolist()
        return out, v, n_path, not n_bad

    def build(self, w: World) -> dict[str, Any]:
        _, v, n_path, _ = self.numbers(w)
        # The sensor rows: id, then x, y, vx, vy, s, d from their columns in v.
        c_x, c_y, c_vx, c_vy, c_s, c_d = self._columns
        rows = [
            [k, v[c_x + k], v[c_y + k], v[c_vx + k], v[c_vy + k], v[c_s + k], v[c_d + k]]
            for k in self._ids
        ]
        path_at = self._path_at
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
            "sensor_fusion": rows,
        }

    def _inexact_numbers(
        self,
        tr: Traffic,
        scalars: tuple[float, float, float, float, float, float, float, float],
        path: np.ndarray,
        x_at: int,
        y_at: int,
        n_path: int,
    ) -> list[float | str]:
        """The frame's numbers with the printer's rule for the values beyond the wire's exact
        range (frame_f32_kernel, then wire_numbers_f32), the cars' Frenet as frame_kernel
        left it in the cache."""
        car_s, car_d = self.cars.last_s, self.cars.last_d
        cars = (tr.x, tr.y, tr.v, tr.j_next, tr.ux, tr.uy, tr.ux2, tr.uy2, car_s, car_d)
        return wire_numbers_f32(frame_f32_kernel(scalars, cars, path, x_at, y_at, n_path))
