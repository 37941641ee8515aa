"""Regressions for the two laps where a flight from an imminent conflict turned into a way
predicted to stay astride past the straddle monitor's 3 s, and so flagged out_of_lane: round
fourteen's sweep lap random #40 (real map, udacity traffic, 1 tick a frame, seed 14000040:
its fourth turn, at t = 265.94 s, into a way predicted 165 steps astride) and Table II's
random lap 1000003 (generated track, udacity, 3 ticks, its second turn at t = 280.14 s into a
way predicted to stop mid-move). Played in closed loop past the incident's moment: the flight
is now refused (planner/lane_change_plan.py `flight_trips_monitor`) and the laps stay clean.

Both are replayed as they were driven: every frame planned (replan_points 1, the default
until round fifteen; held frames redraw lap 14000040 from its first second). A later change to
the planner may redraw the laps so that the scene no longer arises; the `flights_refused`
check says so, and the decision itself stays tested in tests/planner/test_imminent_turn.py."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.sim_telemetry import sim_telemetry
from lanechange.policies import make_controller_factory
from mock_sim.api import MockSim
from planner.config import PlannerConfig


def _play(map_path: Path | None, traffic: str, ticks: int, seed: int, until_s: float) -> None:
    every_frame = PlannerConfig(replan_points=1)
    controller = make_controller_factory("random", map_path, seed=seed, config=every_frame)()
    sim = MockSim(map_path, traffic, seed)
    sim.reset(seed)
    while sim.sim_time_s < until_s:
        control = controller.on_telemetry(sim_telemetry(sim))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks)
    incidents = sim.incident_counts()
    assert sum(incidents.values()) == 0, incidents
    # The scene played out: at least one re-check refused the flight.
    assert controller.stats.flights_refused >= 1, "the lap no longer meets its scene"


@pytest.mark.slow
def test_sweep_lap_14000040_stays_within_the_lane_monitor(real_map_path: Path) -> None:
    _play(real_map_path, "udacity", 1, 14_000_040, until_s=271.0)


def test_table_ii_random_lap_1000003_stays_within_the_lane_monitor() -> None:
    _play(None, "udacity", 3, 1_000_003, until_s=286.0)
