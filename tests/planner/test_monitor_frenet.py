"""The simulator's lane-monitor d as the planner estimates it (planner/monitor_frenet.py),
against the mock simulator's reproduction of the simulator's own Frenet (PROTOCOL.md §5.1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mock_sim.frenet import frenet_many
from mock_sim.track import load_track
from planner.config import PlannerConfig
from planner.manoeuvre import in_straddle_band
from planner.map_tables import map_tables
from planner.track import Track
from tests.planner.conftest import GENERATED_MAP


def _errors(track: Track, map_path: Path) -> tuple[float, float]:
    """Largest |simulator d - our d| and |simulator d - our estimate of it| near the lines."""
    sim_track = load_track(map_path)
    tables = map_tables(track, PlannerConfig())
    s = np.arange(0.0, track.max_s, 0.5)
    raw, corrected = 0.0, 0.0
    for d in (3.1, 3.6, 4.0, 4.4, 4.9, 7.1, 8.0, 8.9):
        x, y = track.to_xy(s, np.full_like(s, d))
        _, sim_d = frenet_many(sim_track, x, y, x, y)
        est = tables.monitor_d_many(s, np.full_like(s, d))
        raw = max(raw, float(np.nanmax(np.abs(sim_d - d))))
        corrected = max(corrected, float(np.nanmax(np.abs(sim_d - est))))
    return raw, corrected


def test_the_estimate_follows_the_simulators_d_on_the_generated_track(
    generated_track: Track,
) -> None:
    raw, corrected = _errors(generated_track, GENERATED_MAP)
    assert corrected < 0.15 < raw


def test_the_estimate_follows_the_simulators_d_on_the_real_map(
    real_track: Track, real_map_path: Path
) -> None:
    # Our spline lies up to 0.8 m off the simulator's polyline; the estimate within the margin
    # the straddle bands add (0.15 m).
    raw, corrected = _errors(real_track, real_map_path)
    assert raw > 0.5
    assert corrected < 0.15


def test_a_point_the_simulator_sees_astride_is_counted_astride(
    real_track: Track, real_map_path: Path
) -> None:
    # Where the simulator's d is 0.25 m or more above ours, a point at d 3.0 by ours (outside
    # even the widened band) is astride by the monitor's measure: it counts.
    tables = map_tables(real_track, PlannerConfig())
    s_m = float(np.flatnonzero(tables.monitor_offset_m[0] > 0.25)[0])
    assert not in_straddle_band(3.0)
    assert in_straddle_band(tables.monitor_d(s_m, 3.0))
