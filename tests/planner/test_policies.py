"""The policies that need no learning."""

from __future__ import annotations

from collections import Counter

from planner.actions import Action
from planner.policies import AdversarialPolicy, KeepLanePolicy, RandomPolicy, RuleBasedPolicy
from planner.scene import Scene, SceneCar


def scene(ego_lane: int, cars: list[tuple[int, float]]) -> Scene:
    return Scene(
        ego_s_m=100.0,
        ego_d_m=2.0 + 4.0 * ego_lane,
        ego_speed_mps=20.0,
        ego_lane=ego_lane,
        target_lane=ego_lane,
        lane_change_active=False,
        cars=tuple(
            SceneCar(i, lane, 100.0 + gap, 2.0 + 4 * lane, gap, 15.0, -5.0)
            for i, (lane, gap) in enumerate(cars)
        ),
        track_length_m=6945.554,
    )


def test_rule_based_keeps_when_free_or_far() -> None:
    p = RuleBasedPolicy()
    assert p.act(scene(1, [])) == Action.KEEP
    assert p.act(scene(1, [(1, 25.0)])) == Action.KEEP
    assert p.act(scene(1, [(1, 20.0)])) == Action.KEEP  # "closer than 20 m"


def test_rule_based_prefers_left() -> None:
    p = RuleBasedPolicy()
    assert p.act(scene(1, [(1, 15.0)])) == Action.LEFT
    assert p.act(scene(1, [(1, 15.0), (0, 40.0), (2, 80.0)])) == Action.LEFT


def test_rule_based_goes_right_when_left_is_worse_or_missing() -> None:
    p = RuleBasedPolicy()
    assert p.act(scene(1, [(1, 15.0), (0, 10.0)])) == Action.RIGHT
    assert p.act(scene(0, [(0, 15.0)])) == Action.RIGHT
    assert p.act(scene(2, [(2, 15.0)])) == Action.LEFT


def test_rule_based_stays_when_no_neighbour_is_better() -> None:
    p = RuleBasedPolicy()
    assert p.act(scene(1, [(1, 15.0), (0, 12.0), (2, 15.0)])) == Action.KEEP
    assert p.act(scene(2, [(2, 15.0), (1, 5.0)])) == Action.KEEP


def test_rule_based_ignores_cars_behind() -> None:
    assert RuleBasedPolicy().act(scene(1, [(1, -5.0)])) == Action.KEEP


def test_keep_lane() -> None:
    assert KeepLanePolicy().act(scene(1, [(1, 5.0)])) == Action.KEEP


def test_random_is_seeded_and_covers_all_actions() -> None:
    p1, p2 = RandomPolicy(7), RandomPolicy(7)
    s = scene(1, [])
    seq1 = [p1.act(s) for _ in range(300)]
    seq2 = [p2.act(s) for _ in range(300)]
    assert seq1 == seq2
    counts = Counter(seq1)
    assert set(counts) == {Action.KEEP, Action.LEFT, Action.RIGHT}
    assert min(counts.values()) > 60


def test_adversarial_asks_for_the_lane_with_the_nearest_car() -> None:
    p = AdversarialPolicy()
    assert p.act(scene(1, [(0, 30.0), (2, -4.0)])) == Action.RIGHT  # 4 m behind beats 30 ahead
    assert p.act(scene(1, [(0, 1.0), (2, -4.0)])) == Action.LEFT
    assert p.act(scene(0, [(1, 50.0)])) == Action.RIGHT  # the only neighbour lane
    assert p.act(scene(2, [])) == Action.LEFT  # no car anywhere: still asks for a change
    assert p.act(scene(1, [])) in (Action.LEFT, Action.RIGHT)
