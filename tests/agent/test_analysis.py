"""The lap-loss breakdown: free-road reference, buckets, changes that did not pay."""

from __future__ import annotations

import numpy as np

from agent.analysis import BUCKETS, LapTrace, drive, unpaid_changes
from agent.model_io import PAPER_MODEL
from agent.policy import DQNPolicy
from planner.policies import KeepLanePolicy, RuleBasedPolicy


def test_unpaid_changes_compare_the_speed_after_with_before() -> None:
    t = np.arange(0.0, 60.0, 0.5)
    v = np.where(t < 20.0, 20.0, np.where(t < 40.0, 22.0, 18.0))
    trace = LapTrace(time_s=list(t), speed_mps=list(v), change_times_s=[20.0, 40.0])
    assert unpaid_changes(trace) == 1  # the first change paid (20 -> 22), the second did not


def test_a_blind_lap_is_the_free_road_and_the_buckets_add_up() -> None:
    free = drive(KeepLanePolicy(), None, "udacity", 5, 5, blind=True, max_sim_s=40.0)
    assert free.summary["collisions"] >= 0 and len(free.distance_m) > 100
    profile = (np.asarray(free.distance_m), np.asarray(free.speed_mps))
    lap = drive(RuleBasedPolicy(), None, "udacity", 5, 5, free=profile, max_sim_s=40.0)
    assert set(lap.lost_s) == set(BUCKETS)
    # The blind lap is never slower than the same lap with traffic in view.
    assert free.summary["distance_m"] >= lap.summary["distance_m"] - 1.0
    # Per-frame losses add up to the time the traffic lap needs beyond the free profile.
    x = np.asarray(lap.distance_m)
    v_free = np.interp(x, profile[0], profile[1])
    v = np.asarray(lap.speed_mps)
    moving = v_free > 1.0
    expected = float(np.sum(1.0 - v[moving] / v_free[moving]) * 5 * 0.02)
    assert abs(sum(lap.lost_s.values()) - expected) < 1e-6


def test_the_shipped_paper_model_loads_for_its_row() -> None:
    assert DQNPolicy.from_file(PAPER_MODEL).state == "paper"
