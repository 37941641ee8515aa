"""Per-map constants the controller reads every frame, built once per (track, config).

The curve speed envelope (planner/speed.py), the road's |curvature| and the offset of the
simulator's lane-monitor d from ours along each lane line (planner/monitor_frenet.py), all on
a 1 m table of s, are the same for every controller on a track: they are cached here (weakly,
per Track object), so a new controller per lap or per episode does not rebuild them.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

from planner.config import PlannerConfig
from planner.monitor_frenet import monitor_d_m, road_directions
from planner.speed import curve_speed_envelope
from planner.track import Track

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class MapTables:
    """1 m tables of one track (index i is s = i m)."""

    max_s: float
    envelope_mps: FloatArray  # allowed speed (curvature cap with braking lead-in)
    abs_curvature_per_m: FloatArray  # |road curvature|
    # (2, n): the simulator's d minus ours on the lane lines d = 4 (row 0) and d = 8 (row 1)
    monitor_offset_m: FloatArray
    # The same tables as lists of floats, for the per-frame reads of one value or a short
    # span (a list index and a max over ~20 floats cost a fraction of numpy's scalar access).
    envelope_list: list[float] = field(init=False, repr=False, compare=False)
    abs_curvature_list: list[float] = field(init=False, repr=False, compare=False)
    monitor_offset_lists: tuple[list[float], list[float]] = field(
        init=False, repr=False, compare=False
    )
    # span -> the max of |curvature| over the `span` entries from each index on (wrapping),
    # built on first use of a span (`curvature_ahead`; a span is int(speed) + 2).
    _curvature_windows: dict[int, list[float]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "envelope_list", self.envelope_mps.tolist())
        object.__setattr__(self, "abs_curvature_list", self.abs_curvature_per_m.tolist())
        lines = self.monitor_offset_m.tolist()
        object.__setattr__(self, "monitor_offset_lists", (lines[0], lines[1]))
        object.__setattr__(self, "_curvature_windows", {})

    def speed_cap_mps(self, s_m: float, cruise_mps: float) -> float:
        """The cruise speed, lowered where the road curves ahead of (unwrapped) s."""
        env = self.envelope_list
        i = int(math.fmod(s_m, self.max_s)) % len(env)
        return min(cruise_mps, env[i])

    def monitor_d(self, s_m: float, d_m: float) -> float:
        """Our (s, d) as the simulator's lane monitor will measure d (the nearer line's offset)."""
        row = self.monitor_offset_lists[0 if d_m < 6.0 else 1]
        return d_m + row[int(math.fmod(s_m, self.max_s)) % len(row)]

    def monitor_d_many(self, s_m: FloatArray, d_m: FloatArray) -> FloatArray:
        """monitor_d of every (s_m[i], d_m[i])."""
        s = np.ascontiguousarray(s_m, dtype=np.float64)
        d = np.ascontiguousarray(d_m, dtype=np.float64)
        if s.shape != d.shape or s.ndim != 1:
            raise ValueError(f"monitor_d_many wants two 1-D arrays alike, not {s.shape}, {d.shape}")
        return _monitor_d_kernel(self.monitor_offset_m, self.max_s, s, d)

    def curvature_ahead(self, s_m: float, v_mps: float) -> float:
        """Worst |curvature| of the road over the next second (from the 1 m table): the max
        over the int(v) + 2 entries from s on, wrapping."""
        kappa = self.abs_curvature_list
        n = len(kappa)
        i = int(math.fmod(s_m, self.max_s)) % n
        span = int(v_mps) + 2
        windows = self._curvature_windows.get(span)
        if windows is None:
            windows = self._window_maxima(span)
            if windows is None:  # no span, or a NaN in the table: the max itself
                if i + span <= n:
                    return max(kappa[i : i + span])
                return max(max(kappa[i:]), max(kappa[: i + span - n]))
        return windows[i]

    def _window_maxima(self, span: int) -> list[float] | None:
        """The maxima of every window of `span` entries (wrapping; the whole table for a span
        past its length), kept for the next frames. np.maximum picks one of its inputs, so
        each is the value Python's max of the window gives; not for a table with NaN (whose
        max depends on the order) nor for an empty window (max raises)."""
        table = self.abs_curvature_per_m
        n = len(table)
        if span < 1 or not np.isfinite(table).all():
            return None
        if span >= n:
            maxima = np.full(n, table.max())
        else:
            ring = np.concatenate((table, table[: span - 1]))
            maxima = ring[:n].copy()
            for k in range(1, span):
                np.maximum(maxima, ring[k : k + n], out=maxima)
        windows: list[float] = maxima.tolist()
        self._curvature_windows[span] = windows
        return windows


_CACHE: weakref.WeakKeyDictionary[Track, dict[PlannerConfig, MapTables]] = (
    weakref.WeakKeyDictionary()
)


def map_tables(track: Track, config: PlannerConfig) -> MapTables:
    """The tables of `track` under `config`, built on first use."""
    per_track = _CACHE.setdefault(track, {})
    tables = per_track.get(config)
    if tables is None:
        env = curve_speed_envelope(track, config)
        s = np.arange(len(env), dtype=np.float64)
        kappa = np.abs(track.curvature(s))
        tables = MapTables(track.max_s, env, kappa, _monitor_offsets(track, s))
        per_track[config] = tables
    return tables


def _monitor_offsets(track: Track, s_m: FloatArray) -> FloatArray:
    """(2, len(s_m)): the simulator's d minus ours at (s, 4) and (s, 8)."""
    directions = road_directions(track.waypoints_xy, track.waypoint_normals)
    rows = []
    for line_d in (4.0, 8.0):
        x, y = track.to_xy(s_m, np.full_like(s_m, line_d))
        rows.append(monitor_d_m(track.waypoints_xy, directions, x, y) - line_d)
    return np.array(rows)


@numba.njit(cache=True)
def _monitor_d_kernel(
    offsets_m: FloatArray, max_s: float, s_m: FloatArray, d_m: FloatArray
) -> FloatArray:
    """MapTables.monitor_d_many's loop: the row of the nearer line, at the 1 m index of
    fmod(s, max_s) truncated (numpy's astype) and wrapped (a floor modulo, as numpy's %)."""
    if d_m.shape[0] != s_m.shape[0]:
        raise ValueError("monitor_d_many wants as many d as s")
    n = offsets_m.shape[1]
    out = np.empty(s_m.shape[0])
    for k in range(s_m.shape[0]):
        i = int(np.fmod(s_m[k], max_s)) % n
        d = d_m[k]
        out[k] = d + (offsets_m[0, i] if d < 6.0 else offsets_m[1, i])
    return out
