"""The adapter from the mock simulator's in-process API to the planner's telemetry type.

`sim_telemetry(sim)` is what `Telemetry.model_validate(sim.telemetry())` gives (the frame
printed as the wire would, parsed and validated) without the text round trip: the simulator
builds the decoded values directly (`MockSim.telemetry_direct`, proven equal to the wire codec
in tests/mock_sim/test_telemetry_direct.py). The frame is still validated: pydantic's check of
one frame costs about 7 us of CPU, less than building the frozen object without it from Python
(about 9 us, measured), so skipping it would buy nothing and lose the check. It lives here
because mock_sim imports no other package of the project (DESIGN.md).
"""

from __future__ import annotations

from mock_sim.api import MockSim
from planner.messages import Telemetry

validate = Telemetry.model_validate  # a module global, so benchmarks can time the call site


def sim_telemetry(sim: MockSim) -> Telemetry:
    """The current frame of `sim` as the planner's validated telemetry."""
    return validate(sim.telemetry_direct())


def wire_telemetry(sim: MockSim) -> Telemetry:
    """The reference path: print the frame, parse it, validate it (what a socket delivers)."""
    return Telemetry.model_validate(sim.telemetry())
