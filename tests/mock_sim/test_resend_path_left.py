"""`World.resend_path_left` is `apply_control` of the path left, re-sent as it was sent.

A planner that holds a frame answers the points it sent and the simulator has not driven yet,
unchanged (planner/lane_controller.py `_answer_held`). In process, the world then keeps the
values it parsed from them instead of parsing them again. For any control, any number of
ticks driven, paths that stand still (points at the car: the trim drops one) and paths on a
lane offset, both ways must give the same world: the same path, bit for bit, and the same
frames after it.
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper
from mock_sim.world import World

_SIMS: dict[tuple[str, int], MockSim] = {}


def _sims(traffic: str, seed: int) -> tuple[MockSim, MockSim]:
    """Two sims of one traffic profile reset to one seed (kept between examples)."""
    pair = []
    for k in (0, 1):
        if (traffic, k) not in _SIMS:
            _SIMS[traffic, k] = MockSim(None, traffic, 0)
        sim = _SIMS[traffic, k]
        sim.reset(seed)
        pair.append(sim)
    return pair[0], pair[1]


def _bits(values: list[float]) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def _same_world(a: World, b: World) -> None:
    assert _bits(a.path_x[a.path_i :]) == _bits(b.path_x[b.path_i :])
    assert _bits(a.path_y[a.path_i :]) == _bits(b.path_y[b.path_i :])
    assert a.controls_applied == b.controls_applied
    assert a.telemetry() == b.telemetry()
    assert a.telemetry_direct() == b.telemetry_direct()


@settings(max_examples=60, deadline=None)
@given(
    traffic=st.sampled_from(["udacity", "dense"]),
    seed=st.integers(0, 2**31 - 1),
    warmup_ticks=st.integers(0, 200),
    offset_m=st.floats(-3.0, 3.0),
    stand_at=st.none() | st.integers(0, 49) | st.integers(-2, 1).map(lambda k: ("car", k)),
    stand_points=st.integers(1, 6),
    driven_ticks=st.integers(0, 60),
    after_ticks=st.integers(0, 5),
)
def test_resend_equals_sending_the_values_again(
    traffic: str,
    seed: int,
    warmup_ticks: int,
    offset_m: float,
    stand_at: int | tuple[str, int] | None,
    stand_points: int,
    driven_ticks: int,
    after_ticks: int,
) -> None:
    by_values, resent = _sims(traffic, seed)  # driven alike, then answered both ways
    driver = LaneKeeper(by_values.track)
    consumed = 0
    x, y = driver.points(consumed)
    while by_values.ticks < warmup_ticks:
        x, y = driver.points(consumed)
        for sim in (by_values, resent):
            sim.apply_control(x, y)
            sim.advance(3)
        consumed += 3
    x, y = driver.points(consumed)
    x = [v + offset_m for v in x]
    if stand_at is not None:  # the path stands still there for a few points
        # ("car", k): about where the car will be once driven_ticks are driven, so that the
        # re-sent path may start on the point the car stands on.
        at = stand_at if isinstance(stand_at, int) else driven_ticks + stand_at[1]
        at = min(max(at, 0), len(x) - 1)
        x[at:at] = [x[at]] * stand_points
        y[at:at] = [y[at]] * stand_points
    for sim in (by_values, resent):
        sim.apply_control(x, y)
        sim.advance(driven_ticks)
    world = resent.world
    n_prev = len(world.path_x) - world.path_i
    by_values.apply_control(x[len(x) - n_prev :], y[len(y) - n_prev :])
    resent.resend_path_left()
    _same_world(by_values.world, world)
    by_values.advance(after_ticks)
    resent.advance(after_ticks)
    _same_world(by_values.world, world)


def test_resend_drops_the_point_the_car_stands_on() -> None:
    """A car at rest on the path's first point left: the trim drops that point, both ways."""
    by_values, resent = MockSim(None, "udacity", 4), MockSim(None, "udacity", 4)
    world = resent.world
    x = [world.x] * 4 + [world.x + 0.1 * k for k in range(1, 20)]
    y = [world.y] * 23
    for sim in (by_values, resent):
        sim.apply_control(x, y)
        sim.advance(1)
    n_before = len(world.path_x) - world.path_i
    by_values.apply_control(x[len(x) - n_before :], y[len(y) - n_before :])
    resent.resend_path_left()
    assert len(world.path_x) == n_before - 1
    _same_world(by_values.world, world)


def test_a_path_set_from_outside_cannot_be_resent() -> None:
    sim = MockSim(None, "udacity", 5)
    sim.world.path_x, sim.world.path_y = [1.0, 2.0], [3.0, 4.0]
    with pytest.raises(ValueError, match="not set by apply_control"):
        sim.resend_path_left()
