"""The controller state machine: sync with consumed points, decisions, illegal actions,
lane-change timing, map mismatch."""

from __future__ import annotations

import numpy as np
import pytest

from planner.actions import Action
from planner.config import PlannerConfig
from planner.errors import MapMismatchError
from planner.lane_controller import LaneChangeController
from planner.scene import Scene
from planner.track import Track
from tests.planner.harness import EgoSim, drive


class Recorder:
    """A policy that answers a fixed script and records when it was asked."""

    def __init__(self, actions: list[Action] | None = None) -> None:
        self.actions = actions or []
        self.asked: list[Scene] = []

    def act(self, scene: Scene) -> Action:
        self.asked.append(scene)
        return (
            self.actions[len(self.asked) - 1]
            if len(self.asked) <= len(self.actions)
            else Action.KEEP
        )


def make(track: Track, policy: Recorder, **cfg: float) -> LaneChangeController:
    return LaneChangeController(track, policy, PlannerConfig(**cfg))  # type: ignore[arg-type]


@pytest.mark.parametrize("consumed", [1, 3, 7, 15])
def test_resends_exact_copies_of_unconsumed_points(generated_track: Track, consumed: int) -> None:
    c = make(generated_track, Recorder(), replan_points=1)
    sim = EgoSim.at(generated_track, 200.0, 6.0)
    first = c.on_telemetry(sim.telemetry(speed_mps=15.0))
    sim.apply(first.next_x, first.next_y)
    sim.advance(consumed)
    second = c.on_telemetry(sim.telemetry())
    keep = min(len(first.next_x) - consumed, c.config.keep_points)
    assert second.next_x[:keep] == first.next_x[consumed : consumed + keep]
    assert second.next_y[:keep] == first.next_y[consumed : consumed + keep]
    assert len(second.next_x) == c.config.horizon_points
    assert c.sim_time_s == pytest.approx(consumed * 0.02)


@pytest.mark.parametrize("consumed", [1, 2])
def test_a_frame_soon_after_a_plan_is_answered_with_the_points_left(
    generated_track: Track, consumed: int
) -> None:
    policy = Recorder()
    c = make(generated_track, policy, replan_points=3)
    sim = EgoSim.at(generated_track, 200.0, 6.0)
    first = c.on_telemetry(sim.telemetry(speed_mps=15.0))
    sim.apply(first.next_x, first.next_y)
    sim.advance(consumed)
    scene = c.scene
    second = c.on_telemetry(sim.telemetry())
    assert consumed < c.config.replan_points
    assert second.next_x == first.next_x[consumed:]
    assert second.next_y == first.next_y[consumed:]
    assert c.scene is scene and c.stats.held_frames == 1
    assert c.sim_time_s == pytest.approx(consumed * 0.02)
    # Once replan_points were driven since the plan, the frame re-plans to the full horizon.
    sim.apply(second.next_x, second.next_y)
    sim.advance(c.config.replan_points - consumed)
    third = c.on_telemetry(sim.telemetry())
    assert len(third.next_x) == c.config.horizon_points
    assert c.scene is not scene and c.stats.held_frames == 1
    assert third.next_x[: c.config.keep_points] == first.next_x[3 : 3 + c.config.keep_points]


@pytest.mark.parametrize(("ticks", "held_share"), [(1, 2 / 3), (2, 1 / 2), (3, 0.0), (5, 0.0)])
def test_the_planner_plans_every_replan_points_whatever_the_ticks_per_frame(
    generated_track: Track, ticks: int, held_share: float
) -> None:
    policy = Recorder()
    c = make(generated_track, policy, decision_period_s=0.5, replan_points=3)
    sim = EgoSim.at(generated_track, 300.0, 6.0)
    drive(c, sim, 6.0, ticks, start_speed_mps=15.0)
    assert c.stats.held_frames / c.stats.frames == pytest.approx(held_share, abs=0.01)
    assert 11 <= len(policy.asked) <= 13  # decisions keep their period: none on a held frame


def test_no_frame_is_held_while_a_change_is_under_way(generated_track: Track) -> None:
    c = make(generated_track, Recorder([Action.LEFT]), decision_period_s=0.5, replan_points=3)
    sim = EgoSim.at(generated_track, 300.0, 6.0)
    first = True
    held_in_change = changing_frames = 0
    while sim.ticks < 8.0 / 0.02:
        active = c.lane_change_active
        before = c.stats.held_frames
        control = c.on_telemetry(sim.telemetry(15.0 if first else None))
        first = False
        if active and c.lane_change_active:
            changing_frames += 1
            held_in_change += c.stats.held_frames - before
        sim.apply(control.next_x, control.next_y)
        sim.advance(1)
    assert c.stats.lane_changes == 1 and changing_frames > 100
    assert held_in_change == 0
    assert c.stats.held_frames > 100  # lane keeping before and after the change is held


def test_lane_keeping_holds_by_default_and_replan_points_1_plans_every_frame(
    generated_track: Track,
) -> None:
    assert PlannerConfig().replan_points == 3  # holding is on (planner/config.py says why)
    c = make(generated_track, Recorder())
    sim = EgoSim.at(generated_track, 300.0, 6.0)
    drive(c, sim, 3.0, 1, start_speed_mps=15.0)
    assert c.stats.held_frames / c.stats.frames == pytest.approx(2 / 3, abs=0.02)
    c = make(generated_track, Recorder(), replan_points=1)
    sim = EgoSim.at(generated_track, 300.0, 6.0)
    drive(c, sim, 3.0, 1, start_speed_mps=15.0)
    assert c.stats.held_frames == 0 and c.stats.frames >= 140


def test_an_action_passed_on_a_held_frame_is_decided_on_a_fresh_scene(
    generated_track: Track,
) -> None:
    c = make(generated_track, Recorder(), replan_points=3)
    sim = EgoSim.at(generated_track, 300.0, 6.0)
    first = c.on_telemetry(sim.telemetry(speed_mps=15.0))
    sim.apply(first.next_x, first.next_y)
    sim.advance(1)
    stale = c.observe(sim.telemetry())
    assert not c.decision_due()  # held: no decision is due
    control = c.plan(Action.LEFT)
    assert c.scene is not stale and c.stats.held_frames == 0
    assert c.last_decision is not None and c.last_decision.action_asked == Action.LEFT
    assert len(control.next_x) == c.config.horizon_points


def test_decisions_follow_the_period_in_sim_time(generated_track: Track) -> None:
    policy = Recorder()
    c = make(generated_track, policy, decision_period_s=0.5)
    sim = EgoSim.at(generated_track, 300.0, 6.0)
    drive(c, sim, 10.0, [1, 2, 3], start_speed_mps=15.0)
    # The car starts on the lane centre: a decision every 0.5 s of sim time (to a frame).
    assert 19 <= len(policy.asked) <= 21
    assert c.stats.decisions == len(policy.asked)


def test_illegal_actions_keep_the_lane_and_are_recorded(generated_track: Track) -> None:
    policy = Recorder([Action.LEFT])
    c = make(generated_track, policy)
    sim = EgoSim.at(generated_track, 300.0, 2.0)  # lane 0: no lane to the left
    drive(c, sim, 0.1, 1, start_speed_mps=15.0)
    d = c.last_decision
    assert d is not None and d.illegal and d.action_asked == Action.LEFT
    assert d.action_taken == Action.KEEP and not d.vetoed
    assert c.stats.illegal == 1 and not c.lane_change_active and c.lane == 0
    policy2 = Recorder([Action.RIGHT])
    c2 = make(generated_track, policy2)
    sim2 = EgoSim.at(generated_track, 300.0, 10.0)  # lane 2: no lane to the right
    drive(c2, sim2, 0.1, 1, start_speed_mps=15.0)
    assert c2.last_decision is not None and c2.last_decision.illegal


@pytest.mark.parametrize("consumed", [[1], [3], [15], [1, 15, 4]])
def test_lane_change_is_quick_and_undisturbed(generated_track: Track, consumed: list[int]) -> None:
    policy = Recorder([Action.LEFT, Action.LEFT, Action.LEFT])
    c = make(generated_track, policy, decision_period_s=0.2)
    sim = EgoSim.at(generated_track, 400.0, 6.0)
    drive(c, sim, 1.0, consumed, start_speed_mps=20.0)
    assert c.stats.lane_changes == 1 and c.lane_change_active and c.target_lane == 0
    asked_at_start = len(policy.asked)
    drive(c, sim, 7.0, consumed)
    assert not c.lane_change_active and c.lane == 0
    _, d = generated_track.to_frenet(np.array(sim.visited_x), np.array(sim.visited_y))
    moving = np.flatnonzero(np.abs(np.diff(d)) > 1e-4)
    duration_s = (moving[-1] - moving[0]) * 0.02
    straddle_s = float(((d > 3.2) & (d < 4.8)).sum()) * 0.02
    assert duration_s < 3.5 and straddle_s < 1.5
    assert abs(d[-1] - 2.0) < 0.05
    # No decision was asked while the change was under way; the next came once settled.
    later = policy.asked[asked_at_start:]
    assert all(not s.lane_change_active for s in later)
    assert later and later[0].ego_lane == 0


def test_slow_car_does_not_start_a_change(generated_track: Track) -> None:
    c = make(generated_track, Recorder([Action.RIGHT]))
    sim = EgoSim.at(generated_track, 300.0, 6.0)
    drive(c, sim, 0.1, 1, start_speed_mps=0.0)
    assert c.last_decision is not None and c.last_decision.vetoed
    assert "speed" in c.last_decision.veto_reason and not c.lane_change_active


def test_lost_sync_restarts_from_telemetry(generated_track: Track) -> None:
    c = make(generated_track, Recorder())
    sim = EgoSim.at(generated_track, 300.0, 6.0)
    drive(c, sim, 1.0, 2, start_speed_mps=15.0)
    assert c.stats.resets == 1
    sim.path_x = [v + 5.0 for v in sim.path_x]  # not what we sent
    control = c.on_telemetry(sim.telemetry())
    assert c.stats.resets == 2 and len(control.next_x) == c.config.horizon_points


def test_map_mismatch_is_raised(generated_track: Track, real_track: Track) -> None:
    c = make(generated_track, Recorder())
    sim = EgoSim.at(real_track, 124.8, 6.0)  # a frame from the real track
    with pytest.raises(MapMismatchError, match="--map"):
        c.on_telemetry(sim.telemetry(speed_mps=0.0))


def test_plan_needs_observe(generated_track: Track) -> None:
    with pytest.raises(RuntimeError):
        make(generated_track, Recorder()).plan(None)
