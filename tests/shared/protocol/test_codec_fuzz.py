"""Property-based fuzzing of the codec (hypothesis), every message type, bounded to a few seconds.

Properties: ``decode`` lets only ``ProtocolError`` escape, whatever the bytes; ``encode`` lets only
``ProtocolError`` escape, whatever a message's fields hold; and whatever either accepts goes through
``decode(encode(...))`` unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from steady_shared.protocol.codec import MAX_CONTAINER_LEN, ProtocolError, decode, encode
from steady_shared.protocol.messages import MESSAGE_TYPES, BatchAck, LearnerStatus, Message

from .test_codec import FACTORIES
from .test_codec_v4 import V4_SAMPLES
from .test_codec_v5 import V5_SAMPLES
from .test_codec_versions import V3_SAMPLES

SAMPLES: dict[str, Any] = {
    **FACTORIES,
    "batch_ack": lambda: BatchAck(
        run_id="run-1", actor_id="actor-0", incarnation=2**63 - 1, next_seq=5, gap=True
    ),
    **{f"{name} v3": make for name, make in V3_SAMPLES.items()},
    **{f"{name} v4": make for name, make in V4_SAMPLES.items()},
    **{f"{name} v5": make for name, make in V5_SAMPLES.items()},
}
assert {name.split()[0] for name in SAMPLES} == set(MESSAGE_TYPES)

FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Values that once took a receiver down, or sit on a boundary of a rule.
INT_EDGES = [0, -1, 1, 2**31 - 1, 2**31, 2**32, 2**62, 2**63 - 1, 2**63, 2**64 - 1, -(2**63), -(2**31)]
FLOAT_EDGES = [3e38, -3e38, 3.4028235e38, 1e308, -1e308, math.nan, math.inf, -math.inf, -0.0, 5e-324]
KILLER_SHAPES = [
    [1, 0, 2147483647],  # issue 8 item 1: numpy raised a plain ValueError
    [1, 0, 2147483647, 2147483647],
    [2**31],
    [2**63],
    [2**64 - 1],
    [-1],
    [0, 2**31 - 1, 4],
]

wire_ints = st.integers(-(2**63), 2**64 - 1) | st.sampled_from(INT_EDGES)
wire_floats = st.floats() | st.sampled_from(FLOAT_EDGES)
wire_scalars = (
    st.none() | st.booleans() | wire_ints | wire_floats | st.text(max_size=12) | st.binary(max_size=48)
)
wire_values = st.recursive(
    wire_scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def array_maps() -> Any:
    dtype = st.sampled_from(["<f4", "|b1", "<f8", ">f4", "f4", "", 5])
    shapes = st.sampled_from(KILLER_SHAPES) | st.lists(wire_ints | st.integers(0, 70), max_size=6)
    return st.fixed_dictionaries({"dtype": dtype, "shape": shapes, "data": st.binary(max_size=300)})


hostile = (
    wire_values
    | array_maps()
    # fresh objects each time: a later mutation may nest more into them
    | st.builds(lambda: [0] * (MAX_CONTAINER_LEN + 1))
    | st.builds(lambda: {f"k{i}": i for i in range(MAX_CONTAINER_LEN + 1)})
    | st.just("x" * 70_000)
)


def equal(a: Message, b: Message) -> bool:
    """Message equality, with NaN equal to NaN where the protocol allows it (status metrics)."""
    if isinstance(a, LearnerStatus) and isinstance(b, LearnerStatus):
        same_metrics = a.metrics.keys() == b.metrics.keys() and all(
            (math.isnan(x) and math.isnan(b.metrics[k])) or x == b.metrics[k] for k, x in a.metrics.items()
        )
        return same_metrics and dataclasses.replace(a, metrics={}) == dataclasses.replace(b, metrics={})
    return a == b


def check_decode(data: bytes) -> None:
    try:
        msg = decode(data)
    except ProtocolError:
        return
    assert equal(decode(encode(msg)), msg)


def paths(obj: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path into a wire map (nested maps included)."""
    out: list[tuple[Any, ...]] = []
    if isinstance(obj, dict):
        for key, value in obj.items():
            out.append((*prefix, key))
            out.extend(paths(value, (*prefix, key)))
    return out


@FUZZ
@given(value=wire_values)
@example(value={"v": 3, "type": "transition_batch"})
@example(value={"v": 2**64 - 1, "type": "command"})
def test_any_msgpack_value_is_a_message_or_a_protocol_error(value: Any) -> None:
    check_decode(msgpack.packb(value, use_bin_type=True))


@pytest.mark.parametrize("name", list(SAMPLES))
@FUZZ
@given(data=st.data())
def test_mutated_messages_are_messages_or_protocol_errors(name: str, data: st.DataObject) -> None:
    wire = msgpack.unpackb(encode(SAMPLES[name]()), raw=False)
    mutations = data.draw(st.integers(1, 3), label="mutations")
    for _ in range(mutations):
        where = paths(wire)
        if not where:
            break
        path = data.draw(st.sampled_from(where), label="path")
        parent = wire
        for key in path[:-1]:
            parent = parent[key]
        action = data.draw(
            st.sampled_from(["replace", "replace", "replace", "delete", "add"]), label="action"
        )
        if action == "replace":
            parent[path[-1]] = data.draw(hostile, label="value")
        elif action == "delete":
            del parent[path[-1]]
        else:
            parent[data.draw(st.text(max_size=8), label="new key")] = data.draw(
                wire_values, label="new value"
            )
        if not isinstance(wire, dict):
            break
    check_decode(msgpack.packb(wire, use_bin_type=True))


@pytest.mark.parametrize("name", list(SAMPLES))
@FUZZ
@given(data=st.data())
def test_cut_and_flipped_bytes_are_messages_or_protocol_errors(name: str, data: st.DataObject) -> None:
    raw = bytearray(encode(SAMPLES[name]()))
    if data.draw(st.booleans(), label="cut"):
        raw = raw[: data.draw(st.integers(0, len(raw) - 1), label="length")]
    else:
        for _ in range(data.draw(st.integers(1, 4), label="flips")):
            raw[data.draw(st.integers(0, len(raw) - 1), label="at")] = data.draw(
                st.integers(0, 255), label="byte"
            )
    check_decode(bytes(raw))


# -- encode: whatever a field holds -----------------------------------------------------------------

numpy_scalars = st.sampled_from(
    [np.int64(-1), np.uint64(2**64 - 1), np.int8(3), np.float32(3e38), np.float64("nan"), np.bool_(True)]
)
arrays = st.sampled_from(
    [
        np.zeros((4, 26), np.float32),
        np.full((4, 6), 3e38, np.float32),
        np.array([1.0, np.nan, 2.0, 3.0], np.float32),
        np.zeros(4, np.float64),
        np.zeros(4, bool),
        np.frombuffer(b"\x00\x02\x01\x00", np.bool_),
        np.zeros((), np.float32),
        np.zeros((0, 3), np.float32),
        np.zeros((4, 26), np.float32)[:, ::2],
        np.zeros(4, np.int64),
        np.array(["a", "b"]),
    ]
)
python_values = (
    wire_values
    | st.sampled_from([-(2**63) - 1, 2**64, 2**1100, "\ud800", "a" * 70_000, (1, 2)])
    | numpy_scalars
    | arrays
    | st.dictionaries(st.text(max_size=6), numpy_scalars | arrays | wire_scalars, max_size=3)
)


@pytest.mark.parametrize("name", list(SAMPLES))
@FUZZ
@given(data=st.data())
def test_encode_of_any_field_value_is_bytes_or_a_protocol_error(name: str, data: st.DataObject) -> None:
    msg = SAMPLES[name]()
    field = data.draw(st.sampled_from([f.name for f in dataclasses.fields(msg)]), label="field")
    value = data.draw(python_values, label="value")
    try:
        # dataclasses.replace runs BoxSpace's own checks only for spaces; a message takes any value
        bad = dataclasses.replace(msg, **{field: value})
    except ValueError:
        return
    try:
        out = encode(bad)
    except ProtocolError:
        return
    back = decode(out)
    assert equal(decode(encode(back)), back)
    assert type(back) is type(msg)
