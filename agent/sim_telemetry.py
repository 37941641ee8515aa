"""The adapter from the mock simulator's in-process API to the planner's telemetry type.

`sim_telemetry(sim)` is what `Telemetry.model_validate(sim.telemetry())` gives (the frame
printed as the wire would, parsed and validated) without the text round trip or pydantic: the
simulator builds the decoded values directly (`MockSim.telemetry_direct`, proven equal to the
wire codec in tests/mock_sim/test_telemetry_direct.py) and `planner.trusted` turns them into
the frozen value object (proven equal to validation in tests/planner/test_trusted.py). It lives
here because mock_sim imports no other package of the project (DESIGN.md).
"""

from __future__ import annotations

from mock_sim.api import MockSim
from planner.messages import Telemetry
from planner.trusted import trusted_telemetry


def sim_telemetry(sim: MockSim) -> Telemetry:
    """The current frame of `sim` as the planner's validated telemetry."""
    return trusted_telemetry(sim.telemetry_direct())


def wire_telemetry(sim: MockSim) -> Telemetry:
    """The reference path: print the frame, parse it, validate it (what a socket delivers)."""
    return Telemetry.model_validate(sim.telemetry())
