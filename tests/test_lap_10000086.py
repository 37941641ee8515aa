"""Regression for random lap #86 of round six's safety sweep (real map, dense traffic, 3 ticks
a frame, seed 10000086), played in closed loop: after three turns of one change, the ego went
on from lane 0 into lane 1 while car 17, alongside in lane 2, cut into lane 1, and the two
collided at t = 68.46 s. The ego was still in lane 0, whose first conflict was 3 s away; the
turn count barred the flight (planner/lane_change_plan.py `take_other_way`)."""

from __future__ import annotations

from pathlib import Path

from lanechange.policies import make_controller_factory
from mock_sim.api import MockSim
from planner.messages import Telemetry

SEED = 10_000_086
TICKS = 3
PAST_THE_CRASH_S = 75.0


def test_random_lap_10000086_passes_the_cut_in_alongside(real_map_path: Path) -> None:
    controller = make_controller_factory("random", real_map_path, seed=SEED)()
    sim = MockSim(real_map_path, "dense", SEED)
    sim.reset(SEED)
    while sim.sim_time_s < PAST_THE_CRASH_S:
        control = controller.on_telemetry(Telemetry.model_validate(sim.telemetry()))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(TICKS)
    assert controller.stats.aborts >= 4  # the scene played out: three turns, then the flight
    assert sim.incident_counts()["collision"] == 0, sim.world.last_collider
    assert sum(sim.incident_counts().values()) == 0, sim.incident_counts()
