"""Issue 9: traffic stays physical under any load (mock_sim.traffic_invariants at every tick).

Hypothesis draws seeds, profiles, car counts up to 200, parked or scattered starts, the map,
and an ego behaviour (keep lane, stop dead in a lane, weave across the lanes); every tick is
checked for overlapping boxes and breaches of the braking rule, every control block for free
cars that fail to speed up, and every stopped car for a stop its rules do not explain.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mock_sim import traffic_invariants as inv
from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper
from mock_sim.world import World
from tests.conftest import REAL_MAP_PATH

MAP = REAL_MAP_PATH if REAL_MAP_PATH.is_file() else None
STOP_TICK = 150  # the stop-dead ego halts here (after it has driven off the start)
WEAVE_PERIOD = 400  # ticks per left-right-left weave


class Ego:
    """The ego's path each 10-tick cycle for one behaviour, from LaneKeeper paths."""

    def __init__(self, sim: MockSim, behaviour: str) -> None:
        self.behaviour = behaviour
        track = sim.track
        self.lanes = [LaneKeeper(track, lane=lane, laps=0.15) for lane in (0, 1, 2)]
        self.consumed = 0

    def control(self, sim: MockSim) -> None:
        if self.behaviour == "stop" and sim.ticks >= STOP_TICK:
            sim.apply_control([], [])  # stops dead where it is
            return
        i = min(self.consumed, self.lanes[1].x.size - 60)
        idx = np.arange(i, i + 50)
        if self.behaviour == "weave":
            # Lateral weight over lanes 0..2, smooth in the point index.
            w = 1.0 - np.cos(2.0 * np.pi * idx / WEAVE_PERIOD)  # 0..2
            lo = np.floor(np.minimum(w, 1.999)).astype(int)
            frac = w - lo
            xs = np.stack([k.x[idx] for k in self.lanes])
            ys = np.stack([k.y[idx] for k in self.lanes])
            cols = np.arange(idx.size)
            x = xs[lo, cols] * (1 - frac) + xs[lo + 1, cols] * frac
            y = ys[lo, cols] * (1 - frac) + ys[lo + 1, cols] * frac
        else:
            x, y = self.lanes[1].x[idx], self.lanes[1].y[idx]
        sim.apply_control(x.tolist(), y.tolist())
        self.consumed += 10


def run_checked(sim: MockSim, behaviour: str, ticks: int) -> list[str]:
    """Drive `ticks` ticks, checking the invariants at every tick; the breaches found."""
    ego = Ego(sim, behaviour)
    watch = inv.StopWatch()
    problems: list[str] = []

    def check(world: World) -> None:
        snap = inv.snapshot(
            world.traffic, world.ticks, (world.x, world.y, world.s, world.d, world.speed_mps)
        )
        for a, b in inv.overlapping_pairs(snap):
            problems.append(f"tick {world.ticks}: cars {a} and {b} overlap")
        for a, b, short in inv.braking_rule_breaches(snap):
            problems.append(f"tick {world.ticks}: car {a} cannot stop for car {b} ({short:.2f} m)")
        problems.extend(watch.update(snap))

    while sim.ticks < ticks and not problems:
        ego.control(sim)
        sim.advance(10, check)
    return problems


@settings(
    max_examples=14,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    seed=st.integers(0, 10**6),
    profile=st.sampled_from(["udacity", "dense"]),
    n_cars=st.one_of(st.sampled_from([1, 12, 24, 200]), st.integers(2, 200)),
    start=st.sampled_from(["parked", "scattered"]),
    behaviour=st.sampled_from(["keep", "stop", "weave"]),
)
def test_traffic_invariants_hold_at_every_tick(
    seed: int, profile: str, n_cars: int, start: str, behaviour: str
) -> None:
    sim = MockSim(MAP, profile, seed, n_cars=n_cars, start=start)
    # Long enough for a stopped ego to hold a queue past the stop limit, short for 200 cars.
    ticks = 900 if n_cars <= 60 else 500
    problems = run_checked(sim, behaviour, ticks)
    assert not problems, problems[:5]


def test_a_car_that_gets_a_leader_by_a_respawn_may_slow() -> None:
    # Seed 68131 (found by the property test above): car 14 respawns 10 m ahead of car 1 one
    # tick into a block in which car 1 was free; car 1 slows for it, as it should.
    sim = MockSim(MAP, "dense", 68131, n_cars=24, start="scattered")
    problems = run_checked(sim, "weave", 900)
    assert not problems, problems[:5]


def test_queue_behind_a_stopped_ego_is_the_legitimate_stop() -> None:
    # Dense traffic behind an ego that stops dead: cars queue (stopped > the limit) and the
    # invariant accepts them only because the chain of leaders ends at the ego.
    sim = MockSim(MAP, "dense", 5, n_cars=60, start="scattered")
    problems = run_checked(sim, "stop", 1200)
    assert not problems, problems[:5]
    stopped = sim.world.traffic.v[sim.world.traffic.active] < inv.STOPPED_MPS
    assert stopped.sum() >= 2


def test_the_invariants_catch_what_they_guard() -> None:
    # The checks are not vacuous: two overlapping cars are found, and break the braking rule.
    sim = MockSim(MAP, "udacity", 1, n_cars=3, start="scattered")
    tr = sim.world.traffic
    tr._place(0, 10, 6.0, 50.0)
    tr._place(1, 10, 6.0, 50.0, 1.0 / tr.length[0])
    w = sim.world
    snap = inv.snapshot(tr, 0, (w.x, w.y, w.s, w.d, 0.0))
    assert inv.overlapping_pairs(snap)
    assert inv.braking_rule_breaches(snap)
    # A free car at rest that does not move is flagged at the block end.
    watch = inv.StopWatch()
    tr._place(2, 60, 2.0, 50.0)
    tr.v[2] = 0.0
    snap = inv.snapshot(tr, 0, (w.x, w.y, w.s, w.d, 0.0))
    assert 2 in inv.free_cars(snap)
    watch.update(snap)
    later = inv.snapshot(tr, 10, (w.x, w.y, w.s, w.d, 0.0))
    assert any("did not speed up" in p for p in watch.update(later))


def test_dense_reproducer_seed_no_longer_jams() -> None:
    # Issue 9's lap 0 (simulator seed 1777000): a slow ego in dense traffic. Before the fix two
    # cars overlapped by tick 158 and every car near the ego stood still from 15 s on.
    sim = MockSim(MAP, "dense", 1777000)
    problems = run_checked(sim, "keep", 1500)
    assert not problems, problems[:5]
    tr = sim.world.traffic
    assert float(np.median(tr.v[tr.active])) > 5.0


def test_lane_changer_stops_for_the_slow_car_in_its_other_lane() -> None:
    # Found by hypothesis: in dense traffic behind an ego that stops dead, car 23 (lane 2,
    # 21.6 m/s) moved toward lane 1 while car 17 braked there 43 m ahead; it followed only the
    # nearest body in its two-lane corridor (a fast car in lane 2), and by tick 634 it could no
    # longer stop for car 17. Now it keeps the rule against the nearest body in each lane.
    sim = MockSim(MAP, "dense", 1, n_cars=24, start="parked")
    problems = run_checked(sim, "stop", 900)
    assert not problems, problems[:5]
