"""Schema versions 2, 3 and 4 side by side, and the single messages that once took a receiver down."""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np
import pytest
from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.messages import (
    ADDED_IN,
    INCARNATION_MAX,
    BatchAck,
    HelloReply,
    TransitionBatch,
    fields_at,
)

from .test_codec import make_batch, make_hello, make_reply


def wire(data: bytes) -> dict[str, Any]:
    return msgpack.unpackb(data, raw=False)


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def rejected(data: bytes, kind: str, needle: str) -> None:
    with pytest.raises(ProtocolError) as info:
        decode(data)
    assert info.value.kind == kind, str(info.value)
    assert needle in str(info.value), str(info.value)


V3_SAMPLES = {
    "actor_hello": lambda: make_hello(incarnation=2**62 + 5, resend_window=4096),
    "hello_reply": lambda: make_reply(incarnation=INCARNATION_MAX, acked_seq=17),
    "transition_batch": lambda: make_batch(incarnation=9, oldest_held=3),
}


@pytest.mark.parametrize("name", list(V3_SAMPLES))
def test_a_message_using_version_3_fields_goes_out_as_version_3(name: str) -> None:
    msg = V3_SAMPLES[name]()
    data = encode(msg)
    on_wire = wire(data)
    assert on_wire["v"] == 3
    assert set(on_wire) == {"v", "type"} | fields_at(name, 3)
    assert ADDED_IN[3][name] <= set(on_wire)
    assert decode(data) == msg


@pytest.mark.parametrize("name", list(V3_SAMPLES))
def test_a_version_2_message_reads_with_the_defaults(name: str) -> None:
    msg = V3_SAMPLES[name]()
    old = {k: v for k, v in wire(encode(msg)).items() if k not in ADDED_IN[3][name]} | {"v": 2}
    back = decode(pack(old))
    for field in ADDED_IN[3][name]:
        assert getattr(back, field) == type(msg).__dataclass_fields__[field].default


@pytest.mark.parametrize("name", list(V3_SAMPLES))
def test_version_3_fields_in_a_version_2_message_are_refused(name: str) -> None:
    on_wire = wire(encode(V3_SAMPLES[name]())) | {"v": 2}
    rejected(pack(on_wire), "schema_version", "exist from schema version 3 on")


def test_a_version_3_message_must_carry_every_field() -> None:
    on_wire = wire(encode(make_batch())) | {"v": 3}
    rejected(pack(on_wire), "field", "missing fields 'incarnation', 'oldest_held'")


def test_batch_ack_is_version_3_only() -> None:
    ack = BatchAck(run_id="run-1", actor_id="actor-0", incarnation=4, next_seq=100, gap=True)
    data = encode(ack)
    assert wire(data)["v"] == 3
    assert decode(data, expect=BatchAck) == ack
    rejected(pack(wire(data) | {"v": 2}), "schema_version", "batch_ack messages exist from schema version 3")


@pytest.mark.parametrize(
    ("field", "value", "kind", "needle"),
    [
        ("incarnation", -1, "field", "transition_batch.incarnation: must be >= 0, got -1"),
        ("incarnation", 2**63, "field", "transition_batch.incarnation"),
        ("oldest_held", -2, "field", "transition_batch.oldest_held: must be >= -1"),
        ("oldest_held", 8, "field", "oldest_held: 8 is past seq 7"),
    ],
)
def test_version_3_batch_fields_are_checked(field: str, value: int, kind: str, needle: str) -> None:
    on_wire = wire(encode(make_batch(incarnation=1, oldest_held=0))) | {field: value}
    rejected(pack(on_wire), kind, needle)


def test_hello_reply_to_a_version_2_actor_stays_version_2() -> None:
    reply: HelloReply = make_reply()
    assert wire(encode(reply))["v"] == 2


# -- single messages that used to escape decode() as something other than ProtocolError -----------

KILLER_SHAPE = [1, 0, 2147483647, 2147483647, 2147483647]


def test_a_batch_array_whose_shape_overflows_numpy_is_a_protocol_error() -> None:
    on_wire = wire(encode(make_batch()))
    on_wire["observations"] = {"dtype": "<f4", "shape": KILLER_SHAPE, "data": b""}
    rejected(pack(on_wire), "shape", "exceeds 2147483647 elements")


def test_a_hello_space_whose_shape_overflows_numpy_is_a_protocol_error() -> None:
    on_wire = wire(encode(make_hello()))
    on_wire["observation_space"]["low"] = {"dtype": "<f4", "shape": KILLER_SHAPE, "data": b""}
    rejected(pack(on_wire), "shape", "exceeds 2147483647 elements")


def test_the_largest_allowed_empty_shape_still_decodes() -> None:
    on_wire = wire(encode(make_batch()))
    on_wire["observations"] = {"dtype": "<f4", "shape": [0, 2**31 - 1], "data": b""}
    on_wire["next_observations"] = on_wire["observations"]
    # it decodes as an array (and is then refused as an empty batch, by rule, not by accident)
    rejected(pack(on_wire), "shape", "empty batch")


def test_nothing_but_protocol_error_escapes_decode(monkeypatch: pytest.MonkeyPatch) -> None:
    # a rule the codec forgot must not kill the receiving thread: simulate one with a constructor bug
    def broken(*args: Any, **kwargs: Any) -> None:
        raise OverflowError("a value numpy could not hold")

    data = encode(make_batch())
    monkeypatch.setattr(np, "vdot", broken)  # the finiteness check of every float array
    rejected(data, "malformed", "OverflowError")


def test_batch_seq_of_2_63_minus_1_decodes_for_the_learner_to_bound() -> None:
    # the codec accepts any int64 seq; the learner bounds how far one actor's sequence may jump
    batch: TransitionBatch = make_batch(seq=2**63 - 1)
    assert decode(encode(batch), expect=TransitionBatch).seq == 2**63 - 1
