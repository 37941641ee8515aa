"""The d that the simulator's lane monitor sees: its own Frenet routine (PROTOCOL.md §5.1).

The simulator measures d against the straight polyline through the waypoints; the planner's d
is measured against a smooth spline that lies up to about 0.8 m off that polyline on the real
map (planner/track.py). The straddle monitor ("Outside of Lane!" after more than 150 steps
with 3.2 < d < 4.8 or 7.2 < d < 8.8) counts in the simulator's d, so a run of steps astride
that our d sees interrupted (our d dipped to 3.1 while the simulator's stayed at 3.3) is one
run to the monitor: a sweep lap (random, seed 6000024) was flagged that way.

`monitor_d_m` follows §5.1 for the ego (the owner car and the point are the same, so the
waypoint used is the one closest to the point); planner/map_tables.py tabulates the offset
between the two d's along each lane line. Pure numpy, for building tables (not per frame).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MAP_CENTRE_XY = (1000.0, 2000.0)  # §5.1 step 4: the sign of d comes from this fixed point


def road_directions(waypoints_xy: FloatArray, normals_xy: FloatArray | None = None) -> FloatArray:
    """(N, 2) road direction at each waypoint: the map's right-vector (dx, dy) rotated 90°,
    (-dy, dx), as the simulator does; without normals, the polyline's direction through the
    waypoint (its neighbours' difference, normalised)."""
    if normals_xy is not None:
        return np.stack([-normals_xy[:, 1], normals_xy[:, 0]], axis=1)
    chord = np.roll(waypoints_xy, -1, axis=0) - np.roll(waypoints_xy, 1, axis=0)
    result: FloatArray = chord / np.hypot(chord[:, 0], chord[:, 1])[:, None]
    return result


def monitor_d_m(
    waypoints_xy: FloatArray, directions_xy: FloatArray, x_m: FloatArray, y_m: FloatArray
) -> FloatArray:
    """The simulator's d (float32 values) of each point (x_m[i], y_m[i]) for a car there."""
    wp = waypoints_xy
    n = len(wp)
    px, py = np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64)
    c = np.argmin((wp[None, :, 0] - px[:, None]) ** 2 + (wp[None, :, 1] - py[:, None]) ** 2, axis=1)
    # Step 2: the segment ends at c + 1 when the point is past waypoint c, else at c.
    past = (wp[c, 0] - px) * directions_xy[c, 0] + (wp[c, 1] - py) * directions_xy[c, 1] < 0.0
    nxt = np.where(past, (c + 1) % n, c)
    prv = (nxt - 1) % n
    # Step 3: perpendicular distance to the (unclamped) segment line.
    ax, ay = wp[prv, 0], wp[prv, 1]
    vx, vy = wp[nxt, 0] - ax, wp[nxt, 1] - ay
    qx, qy = px - ax, py - ay
    t = (qx * vx + qy * vy) / (vx * vx + vy * vy)
    projx, projy = t * vx, t * vy
    d = np.hypot(qx - projx, qy - projy)
    # Step 4: negative when the point is no farther from the map centre than its projection.
    cx, cy = MAP_CENTRE_XY
    inner = np.hypot(cx - px, cy - py) <= np.hypot(cx - ax - projx, cy - ay - projy)
    signed: FloatArray = np.where(inner, -d, d).astype(np.float32).astype(np.float64)
    return signed
