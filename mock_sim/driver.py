"""A reference lane-keeping driver for tests, benchmarks and protocol checks (not a planner).

Invariant: the whole loop's path is precomputed once (lane centre of a periodic cubic spline
through the waypoints, speed ramping at a fixed acceleration up to a constant cruise speed), so
a cycle only slices it: `points(consumed, n)` are the next n points after `consumed` driven ones.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from mock_sim.track import Track

DT_S = 0.02
BLEND_M = 60.0


class LaneKeeper:
    """Holds one lane at a constant speed, starting from rest at the ego start."""

    def __init__(
        self,
        track: Track,
        lane: int = 1,
        speed_mps: float = 20.0,
        accel_mps2: float = 4.0,
        laps: float = 1.3,
    ) -> None:
        knots = np.append(track.s_cum, track.max_s)
        xs = np.append(track.x, track.x[0])
        ys = np.append(track.y, track.y[0])
        sx = CubicSpline(knots, xs, bc_type="periodic")
        sy = CubicSpline(knots, ys, bc_type="periodic")
        lane_d = 2.0 + 4.0 * lane
        # Arc position of the ego start on the spline, by a dense nearest search.
        grid = np.linspace(0.0, track.max_s, 20000, endpoint=False)
        gx, gy = sx(grid), sy(grid)
        i0 = int(np.argmin((gx - track.start_x) ** 2 + (gy - track.start_y) ** 2))
        s0 = grid[i0]
        t0x, t0y = sx(s0, 1), sy(s0, 1)
        # Signed offset of the start from the centre line (right of travel = +).
        d0 = ((track.start_x - gx[i0]) * t0y - (track.start_y - gy[i0]) * t0x) / np.hypot(t0x, t0y)
        total = laps * track.max_s
        s_values = []
        s, v = s0, 0.0
        while s - s0 < total:
            v = min(speed_mps, v + accel_mps2 * DT_S)
            s += v * DT_S
            s_values.append(s)
        run = np.array(s_values) - s0
        # Blend from the start offset into the lane centre over the first BLEND_M metres.
        u = np.clip(run / BLEND_M, 0.0, 1.0)
        d = lane_d + (d0 - lane_d) * (1.0 - u * u * (3.0 - 2.0 * u))
        sv = np.array(s_values) % track.max_s
        tx, ty = sx(sv, 1), sy(sv, 1)
        norm = np.hypot(tx, ty)
        self.x = sx(sv) + d * ty / norm
        self.y = sy(sv) - d * tx / norm
        self.lane = lane
        self.speed_mps = speed_mps

    def points(self, consumed: int, n: int = 50) -> tuple[list[float], list[float]]:
        """The n points after the first `consumed` ones (lists of plain floats)."""
        i = min(consumed, self.x.size - 1)
        return self.x[i : i + n].tolist(), self.y[i : i + n].tolist()
