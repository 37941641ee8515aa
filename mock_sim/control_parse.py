"""Control values as the simulator stores them, with a memo of the values already seen.

A planner re-sends most of its path every frame (the points not yet driven), so most values of
a control were in the previous one. `ControlParser.parse` gives what
`wire.parse_control_floats` gives for each value (as floats), bit for bit: that function works
value by value (its two branches agree wherever both apply), so a value's answer can be
remembered. Keys are compared by value (hash and ==), which is what the answer depends on
(float32 of the value); the one pair of values that compare equal with different answers,
0.0 and -0.0, is never remembered, nor a value whose answer is not finite (the control is
rejected then). tests/mock_sim/test_control_parse.py holds the parser to the reference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mock_sim.wire_fast import parse_control_value

_MEMO_SLACK = 512  # the memo is dropped once it holds this many more values than a control


class ControlParser:
    """parse_control_floats over plain floats, remembering the answers of recent values."""

    def __init__(self) -> None:
        self.memo: dict[float, float] = {}

    def parse(self, values: Sequence[float]) -> list[float] | None:
        """The stored value of each control value, or None if any is not finite (the
        reference's float32 values are then not all finite). Raises TypeError for a value
        that cannot be a dictionary key (the caller falls back to the reference)."""
        memo = self.memo
        if len(memo) > len(values) + _MEMO_SLACK:
            memo.clear()
        missing = set(values).difference(memo)
        if missing:
            if 0.0 in missing:  # 0.0 or -0.0 (a set keeps one of them): value by value
                return self._parse_each(values)
            isfinite = math.isfinite
            for value in missing:
                parsed = parse_control_value(value)
                if not isfinite(parsed):
                    return None
                memo[value] = parsed
        return list(map(memo.__getitem__, values))

    @staticmethod
    def _parse_each(values: Sequence[float]) -> list[float] | None:
        out = [parse_control_value(value) for value in values]
        return out if all(map(math.isfinite, out)) else None
