"""agent.sim_telemetry: the in-process frame equals the wire path (print, parse, validate)."""

from __future__ import annotations

import math
import warnings
from typing import Any

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from agent.sim_telemetry import sim_telemetry, wire_telemetry
from mock_sim.api import MockSim
from mock_sim.driver import LaneKeeper
from planner.messages import Telemetry, validation_reason
from tests.telemetry_identity import assert_same_telemetry

_SIMS: dict[str, MockSim] = {}


@settings(max_examples=25, deadline=None)
@given(
    traffic=st.sampled_from(["udacity", "dense"]),
    seed=st.integers(0, 2**31 - 1),
    ticks=st.integers(0, 300),
    k=st.sampled_from([1, 3, 10]),
)
def test_in_process_frames_equal_the_wire_path(traffic: str, seed: int, ticks: int, k: int) -> None:
    sim = _SIMS.setdefault(traffic, MockSim(None, traffic, 0))
    sim.reset(seed)
    driver = LaneKeeper(sim.track)
    consumed = 0
    while True:
        assert_same_telemetry(sim_telemetry(sim), wire_telemetry(sim))
        if sim.ticks >= ticks:
            break
        sim.apply_control(*driver.points(consumed))
        sim.advance(k)
        consumed += k


def test_on_the_real_map(real_map_path) -> None:
    sim = MockSim(real_map_path, "udacity", 3)
    sim.reset(3)
    driver = LaneKeeper(sim.track)
    for consumed in range(0, 600, 3):
        assert_same_telemetry(sim_telemetry(sim), wire_telemetry(sim))
        sim.apply_control(*driver.points(consumed))
        sim.advance(3)


def _outcome(build: Any, sim: MockSim) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # NaN/inf arithmetic in the Frenet code
        try:
            return build(sim)
        except ValidationError as error:
            return validation_reason(error)


_offset = st.floats(-4.0, 4.0)
# One number of the state spoiled, or none: the edges a state can reach.
_spoil = st.one_of(
    st.none(),
    st.tuples(st.integers(0, 200), st.sampled_from([math.nan, math.inf, -math.inf, 1e39, 1e6])),
)


@settings(max_examples=100, deadline=None)
@given(
    ego=st.tuples(_offset, _offset, _offset, _offset),
    path=st.lists(st.tuples(_offset, _offset), max_size=30),
    cars=st.lists(st.tuples(_offset, _offset, _offset), max_size=12),
    spoil=_spoil,
    seed=st.integers(0, 1000),
)
def test_any_state_gets_the_wire_path_s_object_or_its_reason(
    ego: tuple[float, float, float, float],
    path: list[tuple[float, float]],
    cars: list[tuple[float, float, float]],
    spoil: tuple[int, float] | None,
    seed: int,
) -> None:
    """Valid frames through the trusted build, invalid ones (NaN, off the road, huge) back to
    pydantic: either way what the wire path gives, the rejection reason included."""
    sim = _SIMS.setdefault("udacity", MockSim(None, "udacity", 0))
    sim.reset(seed)
    world = sim.world
    tr = world.traffic
    numbers = [*ego, *(v for p in path for v in p), *(v for c in cars[: len(tr.x)] for v in c)]
    if spoil is not None:
        numbers[spoil[0] % len(numbers)] = spoil[1]
    dx, dy, dyaw, dv = numbers[:4]
    world.x, world.y = world.x + dx, world.y + dy
    world.yaw_rad, world.speed_mps = world.yaw_rad + dyaw, abs(world.speed_mps + 10.0 * dv)
    points = numbers[4 : 4 + 2 * len(path)]
    world.path_x = [world.x + 2.0 * i + ox for i, ox in enumerate(points[0::2])]
    world.path_y = [world.y + oy for oy in points[1::2]]
    world.path_i = 0
    offsets = numbers[4 + 2 * len(path) :]
    for i in range(len(offsets) // 3):
        ox, oy, ov = offsets[3 * i : 3 * i + 3]
        tr.x[i], tr.y[i], tr.v[i] = tr.x[i] + ox, tr.y[i] + oy, tr.v[i] + ov
    got, want = _outcome(sim_telemetry, sim), _outcome(wire_telemetry, sim)
    event("valid" if isinstance(want, Telemetry) else f"rejected: {want}")
    if isinstance(want, Telemetry):
        assert isinstance(got, Telemetry)
        assert_same_telemetry(got, want)
    else:
        assert got == want


def test_a_frame_with_a_nan_is_rejected_as_on_the_wire() -> None:
    sim = MockSim(None, "udacity", 4)
    sim.reset(4)
    sim.world.traffic.x[3] = math.nan
    assert sim.frame_values() is None  # the wire's "NaN" string: not a float frame
    with pytest.raises(ValidationError) as direct, warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sim_telemetry(sim)
    with pytest.raises(ValidationError) as wire, warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        wire_telemetry(sim)
    assert validation_reason(direct.value) == validation_reason(wire.value)
