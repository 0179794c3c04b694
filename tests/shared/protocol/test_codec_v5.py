"""Schema version 5 (training credit): the new message and fields, the version encode picks, and
older peers, which keep reading what a newer learner sends them."""

from __future__ import annotations

import dataclasses
from typing import Any

import msgpack
import pytest
from steady_shared.protocol import codec
from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.messages import (
    ADDED_IN,
    CREDIT_VERSION,
    SCHEMA_VERSION,
    Command,
    Credit,
    fields_at,
)

from .test_codec import make_reply, make_report

V5_SAMPLES = {
    "credit": lambda: Credit(run_id="run-1", actor_id="actor-0", incarnation=2**63 - 1, trained_seq=2**40),
    "hello_reply": lambda: make_reply(incarnation=5, acked_seq=3, grants_credit=True, max_lead_steps=128),
    "episode_report": lambda: make_report(lead_wait_s=12.5, lead_steps=127, cut=True),
    "command": lambda: Command(
        run_id="run-1", command="evaluate", reason="final", actor_id="actor-0", episodes=10, weights_version=7
    ),
}
V5_FIELDS = {
    "hello_reply": {"grants_credit", "max_lead_steps"},
    "episode_report": {"lead_wait_s", "lead_steps", "cut"},
    "command": {"episodes", "weights_version"},
}


def wire(data: bytes) -> dict[str, Any]:
    return msgpack.unpackb(data, raw=False)


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def test_version_5_fields_come_from_their_since_declarations() -> None:
    assert CREDIT_VERSION == 5 and SCHEMA_VERSION >= 5
    assert {name: set(added) for name, added in ADDED_IN[5].items()} == V5_FIELDS
    assert fields_at("credit", 4) == frozenset()
    assert fields_at("credit", 5) == {"run_id", "actor_id", "incarnation", "trained_seq"}


@pytest.mark.parametrize("name", list(V5_SAMPLES))
def test_a_message_using_version_5_goes_out_as_version_5_and_round_trips(name: str) -> None:
    msg = V5_SAMPLES[name]()
    data = encode(msg)
    assert wire(data)["v"] == 5
    assert decode(data) == msg


@pytest.mark.parametrize("name", ["hello_reply", "episode_report"])
def test_at_their_defaults_the_version_5_fields_leave_the_older_bytes(name: str) -> None:
    msg = V5_SAMPLES[name]()
    defaults = {f: type(msg).__dataclass_fields__[f].default for f in V5_FIELDS[name]}
    plain = dataclasses.replace(msg, **defaults)
    on_wire = wire(encode(plain))
    assert on_wire["v"] < 5
    assert not set(on_wire) & V5_FIELDS[name]


def test_a_version_4_peer_refuses_a_credit_naming_the_version(monkeypatch: pytest.MonkeyPatch) -> None:
    data = encode(V5_SAMPLES["credit"]())
    monkeypatch.setattr(codec, "SCHEMA_VERSION", 4)
    with pytest.raises(ProtocolError) as info:
        decode(data)
    assert info.value.kind == "schema_version"
    assert "unknown schema version 5" in str(info.value)


def test_a_credit_in_a_version_4_message_is_refused() -> None:
    on_wire = wire(encode(V5_SAMPLES["credit"]())) | {"v": 4}
    with pytest.raises(ProtocolError) as info:
        decode(pack(on_wire))
    assert "credit messages exist from schema version 5" in str(info.value)


@pytest.mark.parametrize(
    "field, value, needle",
    [
        ("trained_seq", -1, "trained_seq"),
        ("trained_seq", 2**63, "trained_seq"),
        ("incarnation", 2**64 - 1, "incarnation"),
        ("actor_id", "../x", "actor_id"),
    ],
)
def test_a_crafted_credit_is_refused_naming_the_field(field: str, value: Any, needle: str) -> None:
    on_wire = wire(encode(V5_SAMPLES["credit"]())) | {field: value}
    with pytest.raises(ProtocolError) as info:
        decode(pack(on_wire))
    assert needle in str(info.value)


@pytest.mark.parametrize(
    "fields, needle",
    [
        ({"command": "evaluate", "episodes": 0}, "an evaluate command needs episodes >= 1"),
        ({"command": "stop", "episodes": 3}, "an evaluate command needs episodes >= 1, every other one 0"),
        ({"command": "stop", "episodes": 0, "weights_version": 4}, "only an evaluate command names weights"),
        ({"episodes": 10_001}, "episodes"),
    ],
)
def test_an_evaluate_command_is_checked_across_its_fields(fields: dict[str, Any], needle: str) -> None:
    on_wire = wire(encode(V5_SAMPLES["command"]())) | fields
    with pytest.raises(ProtocolError) as info:
        decode(pack(on_wire))
    assert needle in str(info.value)
