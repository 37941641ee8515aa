"""One frame the same object as another: field for field, bit for bit, and in everything other
code does with a frame (equality, hash, repr, dumps, pickle, copy). Shared by the tests of the
trusted build (tests/planner/test_trusted_telemetry.py) and of the in-process frame
(tests/agent/test_sim_telemetry.py)."""

from __future__ import annotations

import pickle
import struct
from typing import Any

from planner.messages import Telemetry


def value_bits(value: Any) -> Any:
    """A value with every float replaced by (type, its bits), recursively through tuples."""
    if isinstance(value, tuple):
        return ("tuple", tuple(value_bits(v) for v in value))
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    return (type(value).__name__, value)


def assert_same_telemetry(got: Telemetry, want: Telemetry) -> None:
    assert type(got) is Telemetry
    assert list(got.__dict__) == list(want.__dict__)
    for name in want.__dict__:
        assert value_bits(got.__dict__[name]) == value_bits(want.__dict__[name]), name
    assert got == want and hash(got) == hash(want) and repr(got) == repr(want)
    assert got.model_fields_set == want.model_fields_set
    assert got.model_extra is None and want.model_extra is None
    assert got.__pydantic_private__ == want.__pydantic_private__
    assert got.model_dump() == want.model_dump()
    assert got.model_dump_json() == want.model_dump_json()
    # What other code does with a frame: pickle it (Ray, the learner process), copy it.
    assert pickle.loads(pickle.dumps(got)) == want and got.model_copy() == want
