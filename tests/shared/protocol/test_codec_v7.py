"""Schema version 7 (interventions): the optional intervened array, the report's count and the
reply's flag; a batch or report without interventions stays what an older peer reads."""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np
import pytest
from steady_shared.protocol.messages import ADDED_IN, INTERVENTION_VERSION, SCHEMA_VERSION, TransitionBatch

from .test_codec import make_batch, make_reply, make_report, pack, rejected, wire_of


def version(data: bytes) -> int:
    value: int = msgpack.unpackb(data, raw=False)["v"]
    return value


def test_version_7_fields_come_from_their_since_declarations() -> None:
    assert INTERVENTION_VERSION == 7 == SCHEMA_VERSION
    assert {name: set(added) for name, added in ADDED_IN[7].items()} == {
        "transition_batch": {"intervened"},
        "episode_report": {"intervened_steps"},
        "hello_reply": {"takes_interventions"},
    }


def test_a_batch_without_interventions_is_written_as_before_and_one_with_them_as_version_7() -> None:
    from steady_shared.protocol.codec import decode, encode

    plain = make_batch(n=4, incarnation=3, oldest_held=0)
    data = encode(plain)
    assert version(data) == 3 and "intervened" not in wire_of(plain)
    assert decode(data).intervened is None
    assert decode(data, expect=TransitionBatch).intervened_mask.tolist() == [False] * 4
    flagged = make_batch(n=4, intervened=np.array([False, True, True, False]))
    data = encode(flagged)
    assert version(data) == 7
    back = decode(data, expect=TransitionBatch)
    assert (
        back == flagged
        and back.intervened is not None
        and back.intervened.tolist() == [False, True, True, False]
    )
    assert not back.intervened.flags.writeable  # a view of the message's bytes, like every array


def test_a_version_7_batch_may_say_nil_and_a_version_6_one_may_not_carry_the_field() -> None:
    from steady_shared.protocol.codec import decode, encode

    data = msgpack.unpackb(encode(make_batch(n=2, intervened=np.array([True, False]))), raw=False)
    data["intervened"] = None
    assert decode(pack(data)).intervened is None
    data["v"] = 6
    rejected(pack(data), "schema_version", "field 'intervened' exists from schema version 7 on")


@pytest.mark.parametrize(
    ("value", "kind", "needle"),
    [
        (np.array([True, False, True]), "shape", "intervened: 3 transitions, observations has 2"),
        (np.zeros((2, 1), bool), "shape", "intervened"),
        (np.array([1, 0], np.int64), "dtype", "intervened"),
        (np.array([0.0, 1.0], np.float32), "dtype", "intervened"),
        ("yes", "field", "intervened"),
    ],
)
def test_crafted_intervened_arrays_are_refused_by_name(value: Any, kind: str, needle: str) -> None:
    from steady_shared.protocol.codec import ProtocolError, encode

    batch = make_batch(n=2)
    wire = msgpack.unpackb(encode(make_batch(n=2, intervened=np.array([True, True]))), raw=False)
    if isinstance(value, np.ndarray):
        wire["intervened"] = {"dtype": value.dtype.str, "shape": list(value.shape), "data": value.tobytes()}
    else:
        wire["intervened"] = value
    rejected(pack(wire), kind, needle)
    with pytest.raises(ProtocolError, match="intervened"):
        encode(
            TransitionBatch(
                **{**{f: getattr(batch, f) for f in batch.__dataclass_fields__}, "intervened": value}
            )
        )


def test_bool_bytes_other_than_0_and_1_are_refused() -> None:
    from steady_shared.protocol.codec import encode

    wire = msgpack.unpackb(encode(make_batch(n=2, intervened=np.array([True, True]))), raw=False)
    wire["intervened"]["data"] = b"\x01\x07"
    rejected(pack(wire), "dtype", "intervened")


def test_the_report_counts_at_most_its_length_and_the_reply_flag_is_version_7() -> None:
    from steady_shared.protocol.codec import ProtocolError, decode, encode

    report = make_report(length=10, intervened_steps=10)
    assert version(encode(report)) == 7 and decode(encode(report)) == report
    assert version(encode(make_report(length=10))) < 7
    with pytest.raises(ProtocolError, match="intervened_steps: 11 is more than the episode's 10 steps"):
        encode(make_report(length=10, intervened_steps=11))
    wire = msgpack.unpackb(encode(report), raw=False)
    wire["intervened_steps"] = 2**63
    rejected(pack(wire), "field", "intervened_steps")
    assert version(encode(make_reply(takes_interventions=True))) == 7
