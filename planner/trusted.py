"""Telemetry from a trusted in-process source, built without pydantic on every frame.

For frames that the project's own simulator built (agent/sim_telemetry.py): a decoded JSON
object in the wire's shape. The frozen value object is filled directly: no plausibility bounds,
no shape or type checks beyond `float()` of every number and equal path lengths. The one check kept is that every
number is finite (one C-level sum per list), so a NaN or infinity, which the wire carries as a
string, still ends in `Telemetry.model_validate` and its ValidationError, as it would through a
socket. Everything that comes off a socket keeps the full validation
(bridge/frames.py never calls this).

Invariant (tests/planner/test_trusted.py): for any object that validation accepts,
`trusted_telemetry(obj)` equals `Telemetry.model_validate(obj)` field by field, bit for bit and
type for type.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from planner.messages import Telemetry

_FIELDS_SET = frozenset(Telemetry.model_fields)


def _build(values: dict[str, Any]) -> Telemetry:
    # What model_construct does minus its per-field alias and default handling (~10 us a frame,
    # as much as validating): a frozen pydantic model is its __dict__ (in field order) plus
    # three bookkeeping attributes. tests/planner/test_trusted.py holds it equal to validation.
    telemetry = object.__new__(Telemetry)
    setattr_ = object.__setattr__
    setattr_(telemetry, "__dict__", values)
    setattr_(telemetry, "__pydantic_fields_set__", set(_FIELDS_SET))
    setattr_(telemetry, "__pydantic_extra__", None)
    setattr_(telemetry, "__pydantic_private__", None)
    return telemetry


def trusted_telemetry(obj: Mapping[str, Any]) -> Telemetry:
    """The planner's Telemetry for a trusted decoded frame (see the module docstring)."""
    try:
        path_x = tuple(map(float, obj["previous_path_x"]))  # float(a float) is that float
        path_y = tuple(map(float, obj["previous_path_y"]))
        rows = tuple([tuple(map(float, row)) for row in obj["sensor_fusion"]])
        scalars = (
            obj["x"],
            obj["y"],
            obj["yaw"],
            obj["speed"],
            obj["s"],
            obj["d"],
            obj["end_path_s"],
            obj["end_path_d"],
        )
        # A string (the wire's NaN/INFINITY) raises TypeError; a non-finite float makes the
        # sum non-finite.
        total = math.fsum(scalars) + sum(path_x) + sum(path_y) + sum(map(sum, rows))
        if not math.isfinite(total) or len(path_x) != len(path_y):
            raise ValueError("non-finite or unequal paths")
    except (KeyError, TypeError, ValueError, OverflowError):
        return Telemetry.model_validate(obj)  # raises the error the wire path would
    x, y, yaw, speed, s, d, end_s, end_d = map(float, scalars)
    return _build(
        {
            "x_m": x,
            "y_m": y,
            "yaw_deg": yaw,
            "speed_mph": speed,
            "s_m": s,
            "d_m": d,
            "previous_path_x": path_x,
            "previous_path_y": path_y,
            "end_path_s_m": end_s,
            "end_path_d_m": end_d,
            "sensor_fusion": rows,
        }
    )
