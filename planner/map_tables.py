"""Per-map constants the controller reads every frame, built once per (track, config).

The curve speed envelope (planner/speed.py) and the road's |curvature|, both on a 1 m table
of s, are the same for every controller on a track: they are cached here (weakly, per Track
object), so a new controller per lap or per episode does not rebuild them.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.config import PlannerConfig
from planner.speed import curve_speed_envelope
from planner.track import Track

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class MapTables:
    """1 m tables of one track (index i is s = i m)."""

    max_s: float
    envelope_mps: FloatArray  # allowed speed (curvature cap with braking lead-in)
    abs_curvature_per_m: FloatArray  # |road curvature|

    def speed_cap_mps(self, s_m: float, cruise_mps: float) -> float:
        """The cruise speed, lowered where the road curves ahead of (unwrapped) s."""
        env = self.envelope_mps
        i = int(math.fmod(s_m, self.max_s)) % len(env)
        return min(cruise_mps, float(env[i]))

    def curvature_ahead(self, s_m: float, v_mps: float) -> float:
        """Worst |curvature| of the road over the next second (from the 1 m table)."""
        kappa = self.abs_curvature_per_m
        n = len(kappa)
        i = int(math.fmod(s_m, self.max_s)) % n
        span = int(v_mps) + 2
        if i + span <= n:
            return float(kappa[i : i + span].max())
        return float(max(kappa[i:].max(), kappa[: i + span - n].max()))


_CACHE: weakref.WeakKeyDictionary[Track, dict[PlannerConfig, MapTables]] = (
    weakref.WeakKeyDictionary()
)


def map_tables(track: Track, config: PlannerConfig) -> MapTables:
    """The tables of `track` under `config`, built on first use."""
    per_track = _CACHE.setdefault(track, {})
    tables = per_track.get(config)
    if tables is None:
        env = curve_speed_envelope(track, config)
        kappa = np.abs(track.curvature(np.arange(len(env), dtype=np.float64)))
        tables = MapTables(track.max_s, env, kappa)
        per_track[config] = tables
    return tables
