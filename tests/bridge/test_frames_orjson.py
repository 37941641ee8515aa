"""The bridge's frames go through orjson; the standard library's json is the reference.

Decoding: `decode_frame` must give the same outcome (the same `Decoded` variant, reason and
validated telemetry, compared through `repr`, which tells -0.0 from 0.0 and ints from floats) as
the json-only decoder, over the RELIABILITY.md corpus, over valid frames with arbitrary values
put into their fields, and over arbitrary text after `42`. Encoding: the control text must parse
back to exactly the values json.dumps's text gives, and be the same text whenever no magnitude
is below 1e-4 (the one formatting difference, see bridge/frames.py).
"""

from __future__ import annotations

import json
import math
from typing import Any
from unittest.mock import patch

from hypothesis import given, settings
from hypothesis import strategies as st

from bridge import frames
from bridge.frames import decode_frame, encode_control
from bridge.samples import MALFORMED_FRAMES, telemetry_frame
from planner.messages import Control

_BASE = json.loads(telemetry_frame(path_points=5)[2:])[1]
_KEYS = sorted(_BASE)


def _reference(text: str) -> frames.Decoded:
    with patch.object(frames, "_parse_json", frames._parse_json_stdlib):
        return decode_frame(text)


def _same_outcome(text: str) -> None:
    assert repr(decode_frame(text)) == repr(_reference(text)), text[:200]


# Values json.dumps can print: huge integers, floats at every scale, NaN and infinities (printed
# as the bare literals the standard library accepts), strings with escapes and surrogates.
_numbers = st.one_of(
    st.integers(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-2e5, max_value=2e5),
)
_leaves = st.one_of(st.none(), st.booleans(), _numbers, st.text(max_size=8))
_values = st.recursive(
    _leaves,
    lambda inner: st.one_of(
        st.lists(inner, max_size=8), st.dictionaries(st.text(max_size=4), inner, max_size=4)
    ),
    max_leaves=30,
)


def test_the_malformed_corpus_decodes_as_before() -> None:
    for _kind, text, _answered in MALFORMED_FRAMES:
        _same_outcome(text)


def test_deep_nesting_and_number_edges_decode_as_before() -> None:
    for payload in (
        "[" * 1100 + "]" * 1100,
        '["telemetry",' + "[" * 1100 + "]" * 1100 + "]",
        '["telemetry",{"x":1e400}]',
        '["telemetry",{"x":18446744073709551616}]',
        '["telemetry",{"x":-0}]',
        '["telemetry",{"x":"\\ud800"}]',
        '["telemetry",{"x":NaN}]',
        '["telemetry",' + "1" * 4400 + "]",
    ):
        _same_outcome("42" + payload)


def test_nesting_json_gave_up_on_by_stack_depth_is_now_decoded() -> None:
    # json.loads gives up near Python's recursion limit, minus the caller's own stack depth;
    # orjson accepts up to 1024 levels whatever the caller, and what it accepts stands.
    text = '42["telemetry",' + "[" * 1020 + "]" * 1020 + "]"
    assert decode_frame(text) == frames.Invalid("payload_not_object")


@settings(max_examples=300, deadline=None)
@given(key=st.sampled_from(_KEYS), value=_values, row=st.integers(0, 4), column=st.integers(0, 6))
def test_a_frame_with_any_value_in_a_field_decodes_as_before(
    key: str, value: Any, row: int, column: int
) -> None:
    data = json.loads(json.dumps(_BASE))
    data[key] = value
    _same_outcome("42" + json.dumps(["telemetry", data]))
    # And the same value inside a sensor row and inside the path.
    data = json.loads(json.dumps(_BASE))
    if data["sensor_fusion"]:
        data["sensor_fusion"][row % len(data["sensor_fusion"])][column] = value
    data["previous_path_x"][row % len(data["previous_path_x"])] = value
    _same_outcome("42" + json.dumps(["telemetry", data]))


@settings(max_examples=300, deadline=None)
@given(value=_values)
def test_any_json_value_after_42_decodes_as_before(value: Any) -> None:
    _same_outcome("42" + json.dumps(value))
    _same_outcome("42" + json.dumps(["telemetry", value]))


@settings(max_examples=300, deadline=None)
@given(text=st.text(max_size=60))
def test_any_text_after_42_decodes_as_before(text: str) -> None:
    _same_outcome("42" + text)
    _same_outcome('42["telemetry",' + text)


_coordinates = st.one_of(
    st.floats(min_value=-1e5, max_value=1e5),
    st.integers(min_value=-100_000, max_value=100_000),
    st.floats(min_value=-1e-3, max_value=1e-3),
)


@settings(max_examples=300, deadline=None)
@given(points=st.lists(st.tuples(_coordinates, _coordinates), max_size=60))
def test_the_control_text_carries_the_same_numbers(points: list[tuple[float, float]]) -> None:
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    text = encode_control(Control(next_x=tuple(xs), next_y=tuple(ys)))
    reference = json.dumps({"next_x": xs, "next_y": ys}, allow_nan=False, separators=(",", ":"))
    assert text.startswith('42["control",') and text.endswith("]")
    body = text[len('42["control",') : -1]
    assert repr(json.loads(body)) == repr(json.loads(reference))
    if all(v == 0 or abs(v) >= 1e-4 for v in xs + ys):
        assert body == reference
    assert all(math.isfinite(v) for v in json.loads(body)["next_x"])
