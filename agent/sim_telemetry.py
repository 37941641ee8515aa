"""The adapter from the mock simulator's in-process API to the planner's telemetry type.

`sim_telemetry(sim)` is what `Telemetry.model_validate(sim.telemetry())` gives (the frame
printed as the wire would, parsed and validated) without the text round trip: the simulator
builds the decoded values directly (`MockSim.telemetry_direct`, proven equal to the wire codec
in tests/mock_sim/test_telemetry_direct.py). The frame is still validated: pydantic's check of
one frame costs about 7 us of CPU, less than building the frozen object without it from Python
(about 9 us, measured), so skipping it would buy nothing and lose the check. A skip that keeps
today's errors (the frame may carry the wire's "NaN" strings, or implausible values) needs a
check just as complete first: written in Python (types, bounds, NaN, row shapes, ids, the
tuples and the object) it cost about 18 us a frame against pydantic's 7.5 us (round nine,
measured on lap frames), so it is not taken. It lives here because mock_sim imports no other
package of the project (DESIGN.md).
"""

from __future__ import annotations

from mock_sim.api import MockSim
from planner.messages import Telemetry

# A module global, so benchmarks can time the call site: the model's own validator, called
# without `model_validate`'s Python wrapper (the same call with the same defaults; ~0.3 us less).
validate = Telemetry.__pydantic_validator__.validate_python


def sim_telemetry(sim: MockSim) -> Telemetry:
    """The current frame of `sim` as the planner's validated telemetry."""
    return validate(sim.telemetry_direct())


def wire_telemetry(sim: MockSim) -> Telemetry:
    """The reference path: print the frame, parse it, validate it (what a socket delivers)."""
    return Telemetry.model_validate(sim.telemetry())
