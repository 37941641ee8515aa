"""Every case of the paper's reward, and collision detection from telemetry positions."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.reward import (
    DecisionOutcome,
    DecisionPeriod,
    _overlapping_cars_sat,
    car_ahead,
    collides,
    overlapping_cars,
    reward,
)
from planner.actions import Action
from tests.agent.helpers import car, scene, telemetry


def outcome(**kwargs: object) -> DecisionOutcome:
    base = dict(
        asked=Action.KEEP,
        illegal=False,
        changed=False,
        car_ahead=True,
        collision=False,
        mean_speed_mph=45.0,
    )
    base.update(kwargs)
    return DecisionOutcome(**base)  # type: ignore[arg-type]


def test_normal_drive_is_the_speed_term() -> None:
    assert reward(outcome(mean_speed_mph=45.0)) == pytest.approx(0.8)
    assert reward(outcome(mean_speed_mph=0.0)) == pytest.approx(-1.0)
    assert reward(outcome(mean_speed_mph=25.0)) == pytest.approx(0.0)


def test_collision_outweighs_everything() -> None:
    assert reward(outcome(collision=True)) == -10.0
    assert reward(outcome(collision=True, asked=Action.LEFT, illegal=True)) == -10.0


def test_illegal_change() -> None:
    assert reward(outcome(asked=Action.LEFT, illegal=True)) == -5.0
    assert reward(outcome(asked=Action.RIGHT, illegal=True, car_ahead=False)) == -5.0


def test_invalid_change_with_no_car_ahead() -> None:
    assert reward(outcome(asked=Action.LEFT, car_ahead=False, changed=True)) == -3.0
    # Penalised even if the safety check vetoed it: the choice was the agent's.
    assert reward(outcome(asked=Action.RIGHT, car_ahead=False, changed=False)) == -3.0
    # Keeping the lane on an empty road is normal drive.
    assert reward(outcome(car_ahead=False)) == pytest.approx(0.8)


def test_legal_change_adds_the_small_penalty() -> None:
    assert reward(outcome(asked=Action.LEFT, changed=True, mean_speed_mph=40.0)) == pytest.approx(
        0.04 * 15 - 0.3
    )


def test_vetoed_change_scores_as_normal_drive() -> None:
    assert reward(outcome(asked=Action.LEFT, changed=False, mean_speed_mph=40.0)) == pytest.approx(
        0.6
    )


def test_car_ahead_uses_the_own_lane_within_60_m() -> None:
    assert car_ahead(scene(ego_lane=1, cars=(car(1, 1, 30.0, 40.0),)))
    assert not car_ahead(scene(ego_lane=1, cars=(car(1, 1, 70.0, 40.0),)))
    assert not car_ahead(scene(ego_lane=1, cars=(car(1, 0, 10.0, 40.0), car(2, 1, -5.0, 40.0))))


def row(id: int, x: float, y: float, vx: float = 20.0, vy: float = 0.0) -> tuple[float, ...]:
    return (id, x, y, vx, vy, 0.0, 6.0)


def test_collision_from_box_overlap() -> None:
    # Same heading (+x): boxes 4.47 m long touch when centres are < 4.47 m apart.
    assert collides(telemetry(rows=(row(1, 104.4, 50.0),)))
    assert not collides(telemetry(rows=(row(1, 104.6, 50.0),)))
    # Side by side: 2.43 m wide.
    assert collides(telemetry(rows=(row(1, 100.0, 52.4),)))
    assert not collides(telemetry(rows=(row(1, 100.0, 52.5),)))
    assert not collides(telemetry(rows=()))


def test_collision_uses_orientation() -> None:
    # A car crossing at 90 degrees 3 m ahead: its 2.43 m width along x reaches back to 1.785 m
    # ahead of our centre, inside our 2.235 m half length, so they overlap; at 3.6 m they don't.
    assert collides(telemetry(rows=(row(1, 103.0, 50.0, vx=0.0, vy=20.0),)))
    assert not collides(telemetry(rows=(row(1, 103.6, 50.0, vx=0.0, vy=20.0),)))
    # The same 3 m gap with the car aligned with us would also overlap (4.47 m long).
    assert collides(telemetry(rows=(row(1, 103.0, 50.0),)))
    # Rotated ego: heading +y (90 deg), car 4 m ahead along +y overlaps, 4 m along +x does not.
    assert collides(telemetry(yaw_deg=90.0, rows=(row(1, 100.0, 54.0, vx=0.0, vy=20.0),)))
    assert not collides(telemetry(yaw_deg=90.0, rows=(row(1, 104.0, 50.0, vx=0.0, vy=20.0),)))


def test_decision_period_means_speed_and_latches_collisions() -> None:
    period = DecisionPeriod()
    period.add(telemetry(speed_mph=40.0))
    period.add(telemetry(speed_mph=50.0, rows=(row(1, 101.0, 50.0),)))
    period.add(telemetry(speed_mph=30.0))
    assert period.frames == 3
    assert period.mean_speed_mph == pytest.approx(40.0)
    assert period.collision
    period.reset()
    assert period.frames == 0 and not period.collision and period.mean_speed_mph == 0.0


@settings(max_examples=200, deadline=None)
@given(
    cars=st.lists(
        st.tuples(
            st.floats(-12.0, 12.0),
            st.floats(-12.0, 12.0),
            st.floats(-25.0, 25.0),
            st.floats(-25.0, 25.0),
        ),
        max_size=6,
    ),
    yaw_deg=st.floats(0.0, 359.0),
)
def test_far_apart_shortcut_gives_the_full_test_s_answer(
    cars: list[tuple[float, float, float, float]], yaw_deg: float
) -> None:
    """The plain-float shortcut for frames with no car near changes no answer."""
    rows = tuple(
        (i, 100.0 + dx, 50.0 + dy, vx, vy, 0.0, 6.0) for i, (dx, dy, vx, vy) in enumerate(cars)
    )
    frame = telemetry(yaw_deg=yaw_deg, rows=rows)
    assert overlapping_cars(frame) == _overlapping_cars_sat(frame)
