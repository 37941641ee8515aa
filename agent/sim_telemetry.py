"""The adapter from the mock simulator's in-process API to the planner's telemetry type.

`sim_telemetry(sim)` is what `Telemetry.model_validate(sim.telemetry())` gives (the frame
printed as the wire would, parsed and validated) without the text round trip and without
pydantic's per-value work: the simulator gives the frame's numbers directly
(`MockSim.frame_values`, the same numbers as `telemetry_direct`, proven equal to the wire codec
in tests/mock_sim/test_telemetry_direct.py), and `planner.trusted_telemetry` checks them
against every rule of the schema in one compiled pass and builds the object (about 3 us
against pydantic's 6, and no dict or row lists to make). A frame that fails any rule, or holds
the wire's NaN strings, is validated by pydantic from `telemetry_direct`, so its error is
exactly the wire path's. Everything that comes off a socket is validated by pydantic
(bridge/). It lives here because mock_sim imports no other package of the project
(DESIGN.md).
"""

from __future__ import annotations

from mock_sim.api import MockSim
from planner.messages import Telemetry
from planner.trusted_telemetry import telemetry_from_columns

# Module globals, so benchmarks can time the call sites: the model's own validator, called
# without `model_validate`'s Python wrapper (the same call with the same defaults; ~0.3 us
# less), and the trusted build.
validate = Telemetry.__pydantic_validator__.validate_python
from_columns = telemetry_from_columns


def sim_telemetry(sim: MockSim) -> Telemetry:
    """The current frame of `sim` as the planner's validated telemetry."""
    frame = sim.frame_values()
    if frame is not None:
        telemetry = from_columns(frame.array, frame.values, frame.n_cars, frame.n_path)
        if telemetry is not None:
            return telemetry
    return validate(sim.telemetry_direct())


def wire_telemetry(sim: MockSim) -> Telemetry:
    """The reference path: print the frame, parse it, validate it (what a socket delivers)."""
    return Telemetry.model_validate(sim.telemetry())
