"""Each message is declared once (messages.py); the codec's decode and encode rules come from that."""

from __future__ import annotations

import dataclasses
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, cast

import msgpack
import numpy as np
import pytest
from steady_shared.protocol import codec, schema
from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.messages import (
    ADDED_IN,
    MESSAGE_TYPES,
    BatchAck,
    Command,
    LearnerStatus,
    PolicyWeights,
)

from .test_codec import FACTORIES, make_batch, make_status, make_weights
from .test_codec_v4 import V4_SAMPLES
from .test_codec_v5 import V5_SAMPLES
from .test_codec_versions import V3_SAMPLES

SAMPLES = {**FACTORIES, "batch_ack": lambda: BatchAck(run_id="r", actor_id="a", incarnation=3, next_seq=9)}


@pytest.mark.parametrize("name", list(MESSAGE_TYPES))
def test_every_field_declares_exactly_one_wire_rule(name: str) -> None:
    cls = MESSAGE_TYPES[name]
    specs = schema.constraints(cls)
    assert [s.name for s in specs] == [f.name for f in dataclasses.fields(cls)]
    assert list(codec._SCHEMAS[name].fields) == [s.name for s in specs]


def test_a_field_without_a_rule_is_refused() -> None:
    @dataclass
    class Loose:
        ok: Annotated[int, schema.Int(0)]
        loose: int

    @dataclass
    class Twice:
        both: Annotated[int, schema.Int(0), schema.Flag()]

    for cls in (Loose, Twice):
        with pytest.raises(TypeError, match="exactly one wire constraint"):
            schema.constraints(cls)


def test_version_3_fields_come_from_their_since_declarations() -> None:
    assert {
        "actor_hello": frozenset({"incarnation", "resend_window"}),
        "hello_reply": frozenset({"incarnation", "acked_seq"}),
        "transition_batch": frozenset({"incarnation", "oldest_held"}),
    } == ADDED_IN[3]
    for name in MESSAGE_TYPES:
        added = {f: v for v, types in ADDED_IN.items() for f in types.get(name, ())}
        assert codec._SCHEMAS[name].added == added
        assert set(codec._SCHEMAS[name].defaults) == set(added)


def sample(name: str) -> Any:
    """The sample message called ``name``: ``"v3:<type>"`` to ``"v5:<type>"`` or a version-2 ``<type>``."""
    for prefix, samples in (("v3:", V3_SAMPLES), ("v4:", V4_SAMPLES), ("v5:", V5_SAMPLES)):
        if name.startswith(prefix):
            return samples[name[3:]]()
    return SAMPLES[name]()


@pytest.mark.parametrize(
    "name",
    [
        *SAMPLES,
        *(f"v3:{n}" for n in V3_SAMPLES),
        *(f"v4:{n}" for n in V4_SAMPLES),
        *(f"v5:{n}" for n in V5_SAMPLES),
    ],
)
def test_encode_checks_the_message_without_decoding_it_again(name: str, monkeypatch: Any) -> None:
    msg = sample(name)
    expected = encode(msg)

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("encode ran a decode step")

    for step in ("_from_wire", "_read_array", "_weight_arrays"):
        monkeypatch.setattr(codec, step, refuse)
    assert encode(msg) == expected


def test_encode_still_refuses_what_decode_refuses_without_decoding() -> None:
    # the checks encode runs on the message itself, one per rule family
    cases: list[tuple[Any, str, str]] = [
        (make_batch(rewards=np.array([1, np.inf, 2, 3], np.float32)), "non_finite", "1 non-finite value"),
        (make_batch(rewards=np.zeros((4, 1), np.float32)), "shape", "expected 1-D array, got shape [4, 1]"),
        (make_batch(observations=np.zeros((), np.float32)), "shape", "expected at least 1-D array"),
        (
            make_batch(terminated=np.frombuffer(b"\x00\x02\x00\x01", np.bool_)),
            "dtype",
            "bool data must hold only bytes 0 and 1",
        ),
        (make_batch(actions=np.zeros((3, 6), np.float32)), "shape", "actions: 3 transitions"),
        (make_batch(incarnation=1, oldest_held=8), "field", "oldest_held: 8 is past seq 7"),
        (make_weights(arrays={}), "field", "must hold at least one array"),
        (make_weights(arrays={"w": np.zeros(3, np.int32)}), "dtype", "expected dtype float32, got int32"),
        (make_status(counters={"x": np.int64(3)}), "field", "expected int, got int64"),
    ]
    for msg, kind, needle in cases:
        with pytest.raises(ProtocolError) as info:
            encode(msg)
        assert info.value.kind == kind, (needle, str(info.value))
        assert needle in str(info.value)


@pytest.mark.parametrize(
    "msg, needle",
    [
        (Command(run_id="r", command="stop", reason="\ud800"), "command.reason: not encodable as UTF-8"),
        (
            make_status(metrics={"bad\udcff": 1.0}),
            "learner_status.metrics key 'bad\\udcff': not encodable as UTF-8",
        ),
        (make_weights(config={"k": "\udfff"}), "policy_weights.config['k']: not encodable as UTF-8"),
        (make_status(metrics={"x": 2**1100}), "learner_status.metrics['x']: expected float, got int"),
        (
            Command(run_id="r", command="stop", reason="", actor_id=cast(Any, np.zeros(3))),
            "command.actor_id: expected str, got ndarray",
        ),
    ],
)
def test_encode_refuses_values_that_once_escaped_as_other_errors(msg: Any, needle: str) -> None:
    # these escaped encode as UnicodeEncodeError, OverflowError or numpy's ValueError, not ProtocolError
    with pytest.raises(ProtocolError) as info:
        encode(msg)
    assert info.value.kind == "field"
    assert needle in str(info.value)


def test_encoded_bytes_are_unchanged_by_the_derived_rules() -> None:
    # the wire format is pinned: v, type, then the fields in declaration order
    msg = SAMPLES["command"]()
    assert list(msgpack.unpackb(encode(msg))) == [
        "v",
        "type",
        "run_id",
        "command",
        "reason",
        "actor_id",
        "seed",
    ]
    weights = make_weights()
    assert isinstance(decode(encode(weights)), PolicyWeights)
    assert isinstance(decode(encode(make_status())), LearnerStatus)


def _documented_fields() -> dict[str, list[tuple[str, int | None]]]:
    """(field, n of its *vn* mark) of the first table under each "### 4.x `type`" heading of protocol.md."""
    doc = (Path(__file__).resolve().parents[3] / "docs" / "protocol.md").read_text()
    out: dict[str, list[tuple[str, int | None]]] = {}
    for section in re.split(r"^### ", doc, flags=re.MULTILINE)[1:]:
        heading = re.match(r"4\.\d+ `(\w+)`", section)
        if heading is None:
            continue
        rows = re.search(r"((?:^\|.*\n)+)", section, flags=re.MULTILINE)
        assert rows is not None, heading.group(1)
        names = []
        for line in rows.group(1).splitlines()[2:]:  # below the header and the --- line
            cell = line.split("|")[1]
            found = re.match(r"\s*`(\w+)`", cell)
            assert found is not None, line
            mark = re.search(r"\*v(\d+)\*", cell)
            names.append((found.group(1), int(mark.group(1)) if mark else None))
        out[heading.group(1)] = names
    return out


def test_the_protocol_doc_lists_every_declared_field() -> None:
    documented = _documented_fields()
    assert set(documented) == set(MESSAGE_TYPES)
    for name, cls in MESSAGE_TYPES.items():
        assert [f for f, _ in documented[name]] == [s.name for s in schema.constraints(cls)], name
        assert dict(documented[name]) == {s.name: s.since for s in schema.constraints(cls)}, name


# sha256 prefixes of encode(sample), identical for the codec before the one-declaration change
# (3bf8857) and after it: the wire did not move. A change here is a wire change: a v2 peer may break.
WIRE_DIGESTS = {
    "actor_hello": "aff76c31f504c0bf",
    "hello_reply": "4baf32d4322978cf",
    "transition_batch": "5f60f17d875bd533",
    "policy_weights": "4947c7f11070bfb0",
    "episode_report": "ecb71d2e0f0562fd",
    "command": "4beaf293e675d12e",
    "learner_status": "bed63bd20aae7592",
    "v3:actor_hello": "bea34d265333678e",
    "v3:hello_reply": "1caf2952a6a0de5b",
    "v3:transition_batch": "389713e90c17fd17",
    # version 4 (on-policy workers), pinned when it was added
    "v4:actor_hello": "47a372c9059855f1",
    "v4:hello_reply": "a4240abd77b4e0ce",
}


@pytest.mark.parametrize("name", list(WIRE_DIGESTS))
def test_the_wire_bytes_are_pinned(name: str) -> None:
    msg = sample(name)
    assert hashlib.sha256(encode(msg)).hexdigest()[:16] == WIRE_DIGESTS[name]


def test_the_batch_ack_wire_is_pinned() -> None:
    ack = BatchAck(run_id="r", actor_id="a", incarnation=3, next_seq=9, gap=True)
    assert hashlib.sha256(encode(ack)).hexdigest()[:16] == "03eb1d10718da3ae"
