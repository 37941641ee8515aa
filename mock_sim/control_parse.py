"""Control values as the simulator stores them, reusing what the previous control parsed.

A planner re-sends the points of its path not yet driven, then appends new ones: most of a
control's values are a run of the previous control's values. `ControlParser.parse_axis` gives
what `wire.parse_control_floats` gives for each value (as floats), bit for bit: that function
works value by value (its two branches agree wherever both apply), so the answer for a run of
values equal (==) to a run of the previous control's is the previous answers. == compares by
value, what the answer depends on (float32 of the value), except for 0.0 and -0.0: a run with
a zero in it is parsed afresh. New values are parsed one by one while few
(wire_fast.parse_control_value), else in one numpy call. Only a control whose values were all
finite is remembered. tests/mock_sim/test_control_parse.py holds the parser to the reference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mock_sim import wire
from mock_sim.wire_fast import parse_control_value

SCALAR_NEW_VALUES = 8  # up to this many new values are parsed one by one, more in one call


def parse_values(values: Sequence[float]) -> list[float]:
    """parse_control_floats(values) as a list of floats, whichever form costs less."""
    if len(values) <= SCALAR_NEW_VALUES:
        return [parse_control_value(value) for value in values]
    parsed: list[float] = wire.parse_control_floats(values).astype(np.float64).tolist()
    return parsed


class ControlParser:
    """parse_control_floats of one axis of controls, reusing the previous control's run."""

    def __init__(self) -> None:
        self.prev_in: list[float] = []
        self.prev_out: list[float] = []

    def parse_axis(self, values: list[float]) -> list[float] | None:
        """The stored value of each control value, or None if any is not finite."""
        head: list[float] = []
        tail = values
        prev_in = self.prev_in
        if values and prev_in:
            try:
                start = prev_in.index(values[0])
            except ValueError:
                start = -1
            if start >= 0:
                k = min(len(values), len(prev_in) - start)
                run = values[:k]
                if run == prev_in[start : start + k] and 0.0 not in run:
                    head = self.prev_out[start : start + k]
                    tail = values[k:]
        out = head + parse_values(tail) if tail else head
        if tail and not all(map(math.isfinite, out[len(head) :])):
            return None
        self.prev_in, self.prev_out = values, out
        return out
