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
(the C library's) may differ in the last bit, are all np.hypot's: the C library's hypot,
which numba's np.hypot calls too (`car_frenet_kernel`, the compiled form of the per-car loop;
tests/mock_sim/test_compiled_kernels.py holds it equal to its source and to the earlier
float loop).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
from numba.extending import register_jitable

from mock_sim.frenet import MAP_CENTRE_XY
from mock_sim.track import Track

# A waypoint w can only tie or beat the hint c for a point p when |w - c| <= 2 |p - c|; the
# bound is taken this much wider (relative and absolute), far beyond any rounding of the
# distances (a few 1e-16 relative), so a waypoint left out has a squared distance strictly
# larger than the hint's, as computed.
_BOUND_REL = 1e-9
_BOUND_ABS_M = 1e-6
NEAR_WAYPOINTS = 24  # neighbours listed per waypoint (a few hundred metres on the real map)
# CarFrenet.table's columns: x, y, reach, wp_dir, seg, then near_d from column 13 on.
TABLE_NEAR_D = 13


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
        # The same tables as arrays, for car_frenet_kernel.
        self.near_d = np.array(near_d, dtype=np.float64).reshape(n, keep)
        self.near_w = np.array(near_w, dtype=np.int64).reshape(n, keep)
        self.reach_a = np.array(self.reach, dtype=np.float64)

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
        self.hint = np.zeros(n_cars, dtype=np.int64)
        # Each car's last position and answer, one array (rows x, y, s, d: one argument of
        # mock_sim.frame_kernel); the names are its row views.
        self.last = np.zeros((4, n_cars))
        self.last[:2] = math.nan
        self.last_x, self.last_y, self.last_s, self.last_d = self.last
        self._wp_dir = np.array(track.wp_dir_l, dtype=np.float64).reshape(-1, 4)
        self._seg = np.array(track.seg_l, dtype=np.float64).reshape(-1, 6)
        # The tables and the cache as mock_sim.frame_kernel takes them (few arguments: each
        # costs a kernel call about 0.07 us): per waypoint one row of x, y, reach, wp_dir (4),
        # seg (6) and near_d (NEAR_WAYPOINTS) (`TABLE_COLUMNS`), near_w, the hints and the
        # last_* rows as one array.
        self.table = np.concatenate(
            (
                track.x[:, None],
                track.y[:, None],
                nearest.reach_a[:, None],
                self._wp_dir,
                self._seg,
                nearest.near_d,
            ),
            axis=1,
        )
        self.kernel_args = (self.table, nearest.near_w, self.hint, self.last)

    def frenet(
        self, xs: Sequence[float] | np.ndarray, ys: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) per car as float64 values before the reference's float32 cast (the caller
        casts: float32(s) of these equals the reference's float32 arrays). The arrays
        returned are the cache itself: read them before the next call."""
        near = self.nearest
        car_frenet_kernel(
            np.asarray(xs, dtype=np.float64),
            np.asarray(ys, dtype=np.float64),
            self.track.x,
            self.track.y,
            near.near_d,
            near.near_w,
            near.reach_a,
            self._wp_dir,
            self._seg,
            self.hint,
            self.last_x,
            self.last_y,
            self.last_s,
            self.last_d,
        )
        return self.last_s, self.last_d


@register_jitable  # compiled into the kernels that call it
def _closest(
    x: float,
    y: float,
    hint: int,
    wx: np.ndarray,
    wy: np.ndarray,
    near_d: np.ndarray,
    near_w: np.ndarray,
    reach: np.ndarray,
) -> int:
    """NearestWaypoints.closest (its reference included: numpy's argmin, the first NaN or
    else the first smallest), the same operations in the same order."""
    dx, dy = wx[hint] - x, wy[hint] - y
    best_d2 = dx * dx + dy * dy
    limit = 2.0 * math.sqrt(best_d2) * (1.0 + _BOUND_REL) + _BOUND_ABS_M
    if not limit < reach[hint]:
        best = 0
        best_v = math.inf
        for w in range(wx.size):
            ex, ey = wx[w] - x, wy[w] - y
            v = ex * ex + ey * ey
            if v != v:
                return w
            if w == 0 or v < best_v:
                best, best_v = w, v
        return best
    best = hint
    for j in range(near_d.shape[1]):
        if near_d[hint, j] > limit:
            break
        w = near_w[hint, j]
        dx, dy = wx[w] - x, wy[w] - y
        d2 = dx * dx + dy * dy
        if d2 < best_d2 or (d2 == best_d2 and w < best):
            best, best_d2 = w, d2
    return best


@numba.njit(cache=True)
def car_frenet_kernel(
    xs: np.ndarray,
    ys: np.ndarray,
    wx: np.ndarray,
    wy: np.ndarray,
    near_d: np.ndarray,
    near_w: np.ndarray,
    reach: np.ndarray,
    wp_dir: np.ndarray,
    seg: np.ndarray,
    hint: np.ndarray,
    last_x: np.ndarray,
    last_y: np.ndarray,
    last_s: np.ndarray,
    last_d: np.ndarray,
) -> None:
    """CarFrenet.frenet's loop over the cars (`cars_frenet`)."""
    cars_frenet(
        xs, ys, wx, wy, near_d, near_w, reach, wp_dir, seg, hint, last_x, last_y, last_s, last_d
    )


@register_jitable  # compiled into the kernels that call it
def cars_frenet(
    xs: np.ndarray,
    ys: np.ndarray,
    wx: np.ndarray,
    wy: np.ndarray,
    near_d: np.ndarray,
    near_w: np.ndarray,
    reach: np.ndarray,
    wp_dir: np.ndarray,
    seg: np.ndarray,
    hint: np.ndarray,
    last_x: np.ndarray,
    last_y: np.ndarray,
    last_s: np.ndarray,
    last_d: np.ndarray,
) -> None:
    """CarFrenet.frenet's loop over the cars, updating the cache arrays (hint, last_*) in
    place: cars at their last position keep their answer (NaN never equals: recomputed)."""
    cx, cy = MAP_CENTRE_XY
    n = wx.size
    for i in range(xs.size):
        px, py = xs[i], ys[i]
        if px == last_x[i] and py == last_y[i]:
            continue
        c = _closest(px, py, hint[i], wx, wy, near_d, near_w, reach)
        hint[i] = c
        # frenet_many: nxt = c + 1 when p is ahead of waypoint c, else c; prv = nxt - 1.
        ahead = (wp_dir[c, 0] - px) * wp_dir[c, 2] + (wp_dir[c, 1] - py) * wp_dir[c, 3] < 0.0
        prv = c if ahead else (c - 1 if c > 0 else n - 1)
        ax, ay, vx, vy, vv, s0 = (
            seg[prv, 0],
            seg[prv, 1],
            seg[prv, 2],
            seg[prv, 3],
            seg[prv, 4],
            seg[prv, 5],
        )
        qx, qy = px - ax, py - ay
        t = (qx * vx + qy * vy) / vv
        projx, projy = t * vx, t * vy
        # The four hypotenuses, np.hypot's (the C library's, in numba and in numpy; not
        # math.hypot, which differs in the last bit): d, the s along the segment, the two
        # centre distances.
        d = np.hypot(qx - projx, qy - projy)
        along = np.hypot(projx, projy)
        to_car = np.hypot(cx - px, cy - py)
        to_proj = np.hypot(cx - (ax + projx), cy - (ay + projy))
        last_s[i] = s0 + along
        last_d[i] = -d if to_car <= to_proj else d
        last_x[i], last_y[i] = px, py
