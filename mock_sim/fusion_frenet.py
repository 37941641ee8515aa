"""The sensor-fusion Frenet of every traffic car (each its own owner), over plain floats.

`CarFrenet.frenet` gives, bit for bit, what `frenet.frenet_many(track, x, y, x, y)` gives (the
reference, kept: tests/mock_sim/test_fusion_frenet.py holds them equal over arbitrary points);
it only costs less, for two reasons, neither of which can change a result:

- the closest waypoint (the reference's full argmin over the squared distances, first index
  on ties) is found exactly from a hint, the car's previous answer (`NearestWaypoints`): only
  the waypoints that could tie or beat the hint's distance are compared (a triangle-inequality
  bound with a margin far above rounding), the rest provably cannot;
- a car that has not moved (a parked car, or a frame between two ticks) gets its previous
  answer back: the result is a pure function of the position.

The projection repeats the reference's operations in the same order over Python floats (IEEE
+, -, *, / round alike in numpy and Python); the hypotenuses, where math.hypot and numpy's
(the C library's) may differ in the last bit, are all taken in one np.hypot call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mock_sim.frenet import MAP_CENTRE_XY
from mock_sim.track import Track

# A waypoint w can only tie or beat the hint c for a point p when |w - c| <= 2 |p - c|; the
# bound is taken this much wider (relative and absolute), far beyond any rounding of the
# distances (a few 1e-16 relative), so a waypoint left out has a squared distance strictly
# larger than the hint's, as computed.
_BOUND_REL = 1e-9
_BOUND_ABS_M = 1e-6
NEAR_WAYPOINTS = 24  # neighbours listed per waypoint (a few hundred metres on the real map)


class NearestWaypoints:
    """Exact `frenet.closest_waypoint` (the reference's argmin) by a search from a hint."""

    def __init__(self, track: Track) -> None:
        xs, ys = track.xl, track.yl
        n = len(xs)
        self.xs, self.ys = xs, ys
        self.track = track
        # Per waypoint c: its NEAR_WAYPOINTS nearest other waypoints w as (|w - c|, w), nearest
        # first, for the bound; a bound reaching past the last of them takes the full argmin.
        # (The distances only bound: numpy's hypot serves as well as any.)
        gx, gy = track.x, track.y
        dist = np.hypot(gx[:, None] - gx[None, :], gy[:, None] - gy[None, :])
        np.fill_diagonal(dist, np.inf)
        keep = min(NEAR_WAYPOINTS, n - 1)
        order = np.argsort(dist, axis=1, kind="stable")[:, :keep]
        near_d = np.take_along_axis(dist, order, axis=1).tolist()
        near_w = order.tolist()
        self.by_dist = [tuple(zip(d, w, strict=True)) for d, w in zip(near_d, near_w, strict=True)]
        # A bound below this reach of c is answered by the list alone.
        self.reach = [row[-1][0] if row else 0.0 for row in self.by_dist]

    def closest(self, x: float, y: float, hint: int) -> int:
        """The index the reference gives for point (x, y); `hint` is any waypoint index (the
        nearer it is to the answer, the fewer waypoints are compared)."""
        xs, ys = self.xs, self.ys
        dx, dy = xs[hint] - x, ys[hint] - y
        best_d2 = dx * dx + dy * dy
        limit = 2.0 * math.sqrt(best_d2) * (1.0 + _BOUND_REL) + _BOUND_ABS_M
        # A far point (some waypoint within the bound is not listed), NaN or overflow: the
        # reference's own argmin decides.
        if not limit < self.reach[hint]:
            return self.reference(x, y)
        best = hint
        for dist, w in self.by_dist[hint]:
            if dist > limit:
                break
            dx, dy = xs[w] - x, ys[w] - y
            d2 = dx * dx + dy * dy
            if d2 < best_d2 or (d2 == best_d2 and w < best):
                best, best_d2 = w, d2
        return best

    def reference(self, x: float, y: float) -> int:
        """frenet.closest_waypoint itself (the same formula as frenet_many's per row)."""
        t = self.track
        return int(np.argmin((t.x - x) ** 2 + (t.y - y) ** 2))


class CarFrenet:
    """frenet_many(track, x, y, x, y) for a fixed set of cars, remembering each car's last
    position, waypoint and answer (an invisible cache: every answer is a function of the
    position alone)."""

    def __init__(self, track: Track, nearest: NearestWaypoints, n_cars: int) -> None:
        self.track = track
        self.nearest = nearest
        self.n_wp = len(track.xl)
        self.wp_dir = track.wp_dir_l
        self.seg = track.seg_l
        # A zero-length segment would divide by zero in Python (numpy gives inf/NaN there).
        self.usable = all(seg[4] > 0.0 for seg in track.seg_l)
        self.hint = [0] * n_cars
        self.last_x: list[float] = [math.nan] * n_cars
        self.last_y: list[float] = [math.nan] * n_cars
        self.last_s: list[float] = [0.0] * n_cars
        self.last_d: list[float] = [0.0] * n_cars

    def frenet(self, xs: Sequence[float], ys: Sequence[float]) -> tuple[list[float], list[float]]:
        """(s, d) per car as float64 values before the reference's float32 cast (the caller
        casts: float32(s) of these equals the reference's float32 arrays)."""
        cx, cy = MAP_CENTRE_XY
        n = self.n_wp
        wp_dir, seg = self.wp_dir, self.seg
        nearest = self.nearest
        hint, last_x, last_y = self.hint, self.last_x, self.last_y
        last_s, last_d = self.last_s, self.last_d
        moved: list[tuple[int, float, float, float]] = []  # (car, s0, x, y)
        hyp_a: list[float] = []
        hyp_b: list[float] = []
        for i, (px, py) in enumerate(zip(xs, ys, strict=True)):
            if px == last_x[i] and py == last_y[i]:
                continue  # the same point (NaN never compares equal: recomputed)
            hint[i] = c = nearest.closest(px, py, hint[i])
            wx, wy, dirx, diry = wp_dir[c]
            # frenet_many: nxt = c + 1 when p is ahead of waypoint c, else c; prv = nxt - 1.
            prv = c if (wx - px) * dirx + (wy - py) * diry < 0.0 else (c - 1) % n
            ax, ay, vx, vy, vv, s0 = seg[prv]
            qx, qy = px - ax, py - ay
            t = (qx * vx + qy * vy) / vv
            projx, projy = t * vx, t * vy
            # The four hypotenuses: d, the s along the segment, the two centre distances.
            hyp_a += (qx - projx, projx, cx - px, cx - (ax + projx))
            hyp_b += (qy - projy, projy, cy - py, cy - (ay + projy))
            moved.append((i, s0, px, py))
        if moved:
            h = np.hypot(hyp_a, hyp_b).tolist()
            rows = zip(moved, h[0::4], h[1::4], h[2::4], h[3::4], strict=True)
            for (i, s0, px, py), d, along, to_car, to_proj in rows:
                last_s[i] = s0 + along
                last_d[i] = -d if to_car <= to_proj else d
                last_x[i], last_y[i] = px, py
        return last_s, last_d
