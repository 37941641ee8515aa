"""The simulator's own Frenet routine (PROTOCOL.md §5.1), quirks included.

Invariant: the waypoint used is the one closest to the *owner* car, not to the point, so
`end_path_s/d` (point = last path point, owner = ego) is projected on the ego's segment (§5.3).
The projection is unsigned and unclamped; the sign of d comes from the fixed map centre
(1000, 2000); results are float32 like the simulator's.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from mock_sim.track import Track

MAP_CENTRE_XY = (1000.0, 2000.0)


def closest_waypoint(track: Track, x: float, y: float) -> int:
    """Index of the waypoint closest to (x, y); the first one wins on ties (strict <)."""
    d2 = (track.x - x) ** 2 + (track.y - y) ** 2
    return int(np.argmin(d2))


def closest_waypoint_near(track: Track, x: float, y: float, hint: int) -> int:
    """closest_waypoint by a local search from `hint` (the previous answer); exact for a car that
    moved less than half a segment since, which holds for one 0.02 s tick."""
    xs, ys = track.xl, track.yl
    n = len(xs)  # not track.n: a property call per tick
    best = hint
    best_d2 = (xs[hint] - x) ** 2 + (ys[hint] - y) ** 2
    for step in (1, -1):
        i = (hint + step) % n
        while True:
            d2 = (xs[i] - x) ** 2 + (ys[i] - y) ** 2
            if d2 < best_d2 or (d2 == best_d2 and i < best):
                best, best_d2 = i, d2
                i = (i + step) % n
            else:
                break
    return best


def frenet_from_waypoint(track: Track, px: float, py: float, c: int) -> tuple[float, float]:
    """(s, d) of point p, given c = the waypoint closest to the owner car. May be NaN.

    The per-waypoint and per-segment constants come from the track's tables (Track.wp_dir_l,
    Track.seg_l), computed once with the same arithmetic."""
    wx, wy, dirx, diry = track.wp_dir_l[c]
    # The segment ends at c + 1 when p is ahead of waypoint c, else at c: it starts at prv.
    prv = c if (wx - px) * dirx + (wy - py) * diry < 0.0 else (c - 1) % len(track.seg_l)
    ax, ay, vx, vy, vv, s0 = track.seg_l[prv]
    qx, qy = px - ax, py - ay
    t = (qx * vx + qy * vy) / vv if vv > 0.0 else math.nan
    projx, projy = t * vx, t * vy
    d = math.hypot(qx - projx, qy - projy)
    s = s0 + math.hypot(projx, projy)
    cx, cy = MAP_CENTRE_XY
    if math.hypot(cx - px, cy - py) <= math.hypot(cx - ax - projx, cy - ay - projy):
        d = -d
    fs, fd = _F32_PAIR.unpack(_F32_PAIR.pack(s, d))
    return fs, fd


_F32_PAIR = struct.Struct("ff")  # one round trip through float32 for both values


def frenet_many(
    track: Track, px: np.ndarray, py: np.ndarray, owner_x: np.ndarray, owner_y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised frenet for points p owned by cars at owner (arrays of equal length)."""
    n = track.n
    d2 = (track.x[None, :] - owner_x[:, None]) ** 2 + (track.y[None, :] - owner_y[:, None]) ** 2
    c = np.argmin(d2, axis=1)
    dirx, diry = -track.ny[c], track.nx[c]
    ahead = (track.x[c] - px) * dirx + (track.y[c] - py) * diry < 0.0
    nxt = np.where(ahead, (c + 1) % n, c)
    prv = (nxt - 1) % n
    ax, ay = track.x[prv], track.y[prv]
    vx, vy = track.x[nxt] - ax, track.y[nxt] - ay
    qx, qy = px - ax, py - ay
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (qx * vx + qy * vy) / (vx * vx + vy * vy)
    projx, projy = t * vx, t * vy
    d = np.hypot(qx - projx, qy - projy)
    s = track.s_cum[prv] + np.hypot(projx, projy)
    cx, cy = MAP_CENTRE_XY
    inner = np.hypot(cx - px, cy - py) <= np.hypot(cx - (ax + projx), cy - (ay + projy))
    d = np.where(inner, -d, d)
    return s.astype(np.float32), d.astype(np.float32)


def closest_and_frenet(track: Track, x: float, y: float, hint: int) -> tuple[int, float, float]:
    """(closest_waypoint_near, then frenet_from_waypoint of the car itself) in one call: the
    ego's per-tick Frenet. The same operations in the same order as the two functions, so the
    same bits (tests/mock_sim/test_tick_fast.py); one call and one set of table lookups."""
    xs, ys = track.xl, track.yl
    n = len(xs)
    best = hint
    best_d2 = (xs[hint] - x) ** 2 + (ys[hint] - y) ** 2
    # The search's two directions unrolled: forward (step 1), then backward (step -1).
    i = (hint + 1) % n
    while True:
        d2 = (xs[i] - x) ** 2 + (ys[i] - y) ** 2
        if d2 < best_d2 or (d2 == best_d2 and i < best):
            best, best_d2 = i, d2
            i = (i + 1) % n
        else:
            break
    i = (hint - 1) % n
    while True:
        d2 = (xs[i] - x) ** 2 + (ys[i] - y) ** 2
        if d2 < best_d2 or (d2 == best_d2 and i < best):
            best, best_d2 = i, d2
            i = (i - 1) % n
        else:
            break
    # frenet_from_waypoint(track, x, y, best).
    seg_l = track.seg_l
    wx, wy, dirx, diry = track.wp_dir_l[best]
    prv = best if (wx - x) * dirx + (wy - y) * diry < 0.0 else (best - 1) % len(seg_l)
    ax, ay, vx, vy, vv, s0 = seg_l[prv]
    qx, qy = x - ax, y - ay
    t = (qx * vx + qy * vy) / vv if vv > 0.0 else math.nan
    projx, projy = t * vx, t * vy
    hypot = _hypot
    d = hypot(qx - projx, qy - projy)
    s = s0 + hypot(projx, projy)
    if hypot(_CX - x, _CY - y) <= hypot(_CX - ax - projx, _CY - ay - projy):
        d = -d
    fs, fd = _unpack_f32(_pack_f32(s, d))
    return best, fs, fd


_CX, _CY = MAP_CENTRE_XY
_hypot = math.hypot
_pack_f32, _unpack_f32 = _F32_PAIR.pack, _F32_PAIR.unpack
