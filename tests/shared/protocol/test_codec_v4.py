"""Schema version 4 (on-policy workers): the new fields, the version encode picks, and older peers."""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any

import msgpack
import pytest
from steady_shared.protocol import codec, messages
from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.messages import (
    ADDED_IN,
    ON_POLICY_VERSION,
    SCHEMA_VERSION,
    ActorHello,
    HelloReply,
    fields_at,
    refusal_for_algorithm,
)
from steady_shared.protocol.schema import Int, Since

from .test_codec import make_hello, make_reply
from .test_codec_versions import V3_SAMPLES

V4_SAMPLES = {
    "actor_hello": lambda: make_hello(incarnation=2**62 + 5, resend_window=4096, protocol=4),
    "hello_reply": lambda: make_reply(incarnation=77, acked_seq=17, algorithm="ppo", rollout_steps=2048),
}
V4_FIELDS = {"actor_hello": {"protocol"}, "hello_reply": {"algorithm", "rollout_steps"}}


def wire(data: bytes) -> dict[str, Any]:
    return msgpack.unpackb(data, raw=False)


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def rejected(data: bytes, kind: str, needle: str) -> None:
    with pytest.raises(ProtocolError) as info:
        decode(data)
    assert info.value.kind == kind, str(info.value)
    assert needle in str(info.value), str(info.value)


def test_version_4_fields_come_from_their_since_declarations() -> None:
    assert ON_POLICY_VERSION == 4 <= SCHEMA_VERSION
    assert {name: set(added) for name, added in ADDED_IN[4].items()} == V4_FIELDS
    for name, added in V4_FIELDS.items():
        assert {f for f, v in codec._SCHEMAS[name].added.items() if v == 4} == added
        assert fields_at(name, 4) - fields_at(name, 3) == added
    assert fields_at("batch_ack", 2) == frozenset()
    assert fields_at("batch_ack", 4) == fields_at("batch_ack", 3) != frozenset()


@pytest.mark.parametrize("name", list(V4_SAMPLES))
def test_a_message_using_version_4_fields_goes_out_as_version_4_with_every_field(name: str) -> None:
    msg = V4_SAMPLES[name]()
    data = encode(msg)
    on_wire = wire(data)
    assert on_wire["v"] == 4
    assert set(on_wire) == {"v", "type"} | fields_at(name, 4)
    assert decode(data) == msg


def test_a_version_4_field_alone_still_writes_every_older_field() -> None:
    reply = make_reply(algorithm="a2c", rollout_steps=5)  # incarnation and acked_seq at their defaults
    on_wire = wire(encode(reply))
    assert on_wire["v"] == 4
    assert on_wire["incarnation"] == 0 and on_wire["acked_seq"] == 0
    assert decode(encode(reply)) == reply


@pytest.mark.parametrize("name", list(V3_SAMPLES))
def test_version_3_messages_stay_version_3_and_decode(name: str) -> None:
    msg = V3_SAMPLES[name]()
    on_wire = wire(encode(msg))
    assert on_wire["v"] == 3
    assert not set(on_wire) & V4_FIELDS.get(name, set())
    back = decode(pack(on_wire))
    assert back == msg
    for field in V4_FIELDS.get(name, ()):
        assert getattr(back, field) == type(msg).__dataclass_fields__[field].default


@pytest.mark.parametrize("name", list(V4_SAMPLES))
def test_version_3_bytes_of_a_version_4_message_read_with_the_v4_defaults(name: str) -> None:
    msg = V4_SAMPLES[name]()
    old = {k: v for k, v in wire(encode(msg)).items() if k not in V4_FIELDS[name]} | {"v": 3}
    back = decode(pack(old))
    assert back == dataclasses.replace(
        msg, **{f: type(msg).__dataclass_fields__[f].default for f in V4_FIELDS[name]}
    )


def test_version_4_fields_in_older_messages_are_refused_naming_the_version() -> None:
    on_wire = wire(encode(V4_SAMPLES["hello_reply"]()))
    rejected(
        pack(on_wire | {"v": 3}),
        "schema_version",
        "fields 'algorithm', 'rollout_steps' exist from schema version 4 on",
    )
    rejected(
        pack(on_wire | {"v": 2}),
        "schema_version",
        "fields 'acked_seq', 'incarnation' exist from schema version 3 on, "
        "'algorithm', 'rollout_steps' from schema version 4 on",
    )
    hello = wire(encode(V4_SAMPLES["actor_hello"]()))
    rejected(
        pack(hello | {"v": 3}),
        "schema_version",
        "actor_hello: field 'protocol' exists from schema version 4 on",
    )


def test_a_version_4_message_must_carry_every_field() -> None:
    on_wire = wire(encode(V3_SAMPLES["hello_reply"]())) | {"v": 4}
    rejected(pack(on_wire), "field", "hello_reply: missing fields 'algorithm', 'rollout_steps'")
    on_wire = wire(encode(make_hello())) | {"v": 4}
    rejected(pack(on_wire), "field", "missing fields 'incarnation', 'protocol', 'resend_window'")


def test_a_sac_reply_is_the_version_2_bytes_of_before() -> None:
    # the same message as test_codec_schema's pinned "hello_reply": the v4 defaults change nothing
    sac = make_reply(algorithm="sac", rollout_steps=0)
    assert encode(sac) == encode(make_reply())
    assert wire(encode(sac))["v"] == 2
    assert "algorithm" not in wire(encode(sac))


def test_a_ppo_reply_is_version_4_which_a_version_3_decoder_refuses(monkeypatch: pytest.MonkeyPatch) -> None:
    data = encode(make_reply(algorithm="ppo", rollout_steps=2048))
    assert wire(data)["v"] == 4
    monkeypatch.setattr(codec, "SCHEMA_VERSION", 3)  # the range check of a version-3 peer
    rejected(data, "schema_version", "unknown schema version 4 (this peer speaks 2 to 3)")
    assert decode(encode(make_reply())) == make_reply()  # a SAC reply it still reads


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("rollout_steps", 2**63, "hello_reply.rollout_steps: must be >= 0, got 9223372036854775808"),
        ("rollout_steps", 2**64 - 1, "hello_reply.rollout_steps: must be >= 0"),
        ("rollout_steps", -1, "hello_reply.rollout_steps: must be >= 0, got -1"),
        ("rollout_steps", -(2**63), "hello_reply.rollout_steps: must be >= 0"),
        ("rollout_steps", "2048", "hello_reply.rollout_steps: expected int, got str"),
        ("rollout_steps", True, "hello_reply.rollout_steps: expected int, got bool"),
        ("rollout_steps", 2048.0, "hello_reply.rollout_steps: expected int, got float"),
        ("rollout_steps", None, "hello_reply.rollout_steps: expected int, got nil"),
        (
            "algorithm",
            "dqn",
            "hello_reply.algorithm: unknown algorithm 'dqn' (allowed: ['a2c', 'ppo', 'sac', 'td3'])",
        ),
        ("algorithm", "PPO", "hello_reply.algorithm: unknown algorithm 'PPO'"),
        ("algorithm", "", "hello_reply.algorithm: unknown algorithm ''"),
        ("algorithm", "ppo\x00", "hello_reply.algorithm: unknown algorithm"),
        ("algorithm", 3, "hello_reply.algorithm: expected str, got int"),
        ("algorithm", b"ppo", "hello_reply.algorithm: expected str, got bytes"),
        ("algorithm", ["ppo"], "hello_reply.algorithm: expected str, got list"),
        ("algorithm", None, "hello_reply.algorithm: expected str, got nil"),
    ],
)
def test_crafted_reply_fields_are_protocol_errors_naming_the_field(
    field: str, value: Any, needle: str
) -> None:
    on_wire = wire(encode(V4_SAMPLES["hello_reply"]())) | {field: value}
    rejected(pack(on_wire), "field", needle)


@pytest.mark.parametrize(
    ("value", "needle"),
    [
        (-1, "actor_hello.protocol: must be >= 0, got -1"),
        (2**63, "actor_hello.protocol: must be >= 0, got 9223372036854775808"),
        ("4", "actor_hello.protocol: expected int, got str"),
        (True, "actor_hello.protocol: expected int, got bool"),
        (4.0, "actor_hello.protocol: expected int, got float"),
    ],
)
def test_crafted_hello_protocol_is_a_protocol_error_naming_the_field(value: Any, needle: str) -> None:
    on_wire = wire(encode(V4_SAMPLES["actor_hello"]())) | {"protocol": value}
    rejected(pack(on_wire), "field", needle)


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        (
            {"algorithm": "sac", "rollout_steps": 64},
            "hello_reply.rollout_steps: must be 0 for algorithm 'sac', got 64",
        ),
        ({"algorithm": "ppo", "rollout_steps": 0}, "an accepted ppo reply needs rollout_steps >= 1"),
        ({"algorithm": "a2c", "rollout_steps": 0}, "an accepted a2c reply needs rollout_steps >= 1"),
    ],
)
def test_rollout_steps_must_fit_the_algorithm(overrides: dict[str, Any], needle: str) -> None:
    with pytest.raises(ProtocolError) as info:
        encode(make_reply(**overrides))
    assert info.value.kind == "field" and needle in str(info.value)
    on_wire = wire(encode(V4_SAMPLES["hello_reply"]())) | overrides
    rejected(pack(on_wire), "field", needle)


def test_a_refused_on_policy_reply_may_leave_rollout_steps_at_0() -> None:
    refusal = make_reply(accepted=False, reason="no", algorithm="ppo", rollout_steps=0)
    assert decode(encode(refusal)) == refusal


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        ({"algorithm": "dqn"}, "hello_reply.algorithm: unknown algorithm 'dqn'"),
        ({"algorithm": 1}, "hello_reply.algorithm: expected str, got int"),
        ({"algorithm": "ppo", "rollout_steps": 2**63}, "hello_reply.rollout_steps: must be >= 0"),
        ({"algorithm": "ppo", "rollout_steps": 8.0}, "hello_reply.rollout_steps: expected int, got float"),
    ],
)
def test_encode_refuses_crafted_reply_fields(overrides: dict[str, Any], needle: str) -> None:
    with pytest.raises(ProtocolError) as info:
        encode(make_reply(**overrides))
    assert info.value.kind == "field" and needle in str(info.value)


def test_encode_refuses_a_crafted_hello_protocol() -> None:
    with pytest.raises(ProtocolError, match=r"actor_hello\.protocol: must be >= 0, got -1"):
        encode(make_hello(protocol=-1))


# -- what the learner calls to refuse an actor that cannot run an on-policy rollout -------------------


def hello_from_the_wire(**overrides: Any) -> ActorHello:
    return decode(encode(make_hello(**overrides)), expect=ActorHello)


def test_only_a_version_4_hello_is_on_policy_capable() -> None:
    assert not hello_from_the_wire().on_policy_capable  # version 2
    assert not hello_from_the_wire(incarnation=3, resend_window=8).on_policy_capable  # version 3
    assert not hello_from_the_wire(protocol=3).on_policy_capable  # says it speaks 3
    assert hello_from_the_wire(protocol=4).on_policy_capable
    assert hello_from_the_wire(protocol=5).on_policy_capable  # a newer actor speaks 4 as well


@pytest.mark.parametrize("algorithm", ["ppo", "a2c"])
@pytest.mark.parametrize("role", ["train", "eval"])
def test_an_older_actor_joining_an_on_policy_run_is_refused_with_a_reason(algorithm: str, role: str) -> None:
    old = hello_from_the_wire(incarnation=3, resend_window=8, role=role)
    assert refusal_for_algorithm(old, algorithm) == (
        f"this run trains {algorithm}: the actor must speak protocol version 4 "
        "(it sent a version-2 or version-3 hello)"
    )
    assert refusal_for_algorithm(hello_from_the_wire(protocol=3, role=role), algorithm).endswith(
        "(it sent protocol 3)"
    )
    assert refusal_for_algorithm(hello_from_the_wire(protocol=4, role=role), algorithm) == ""


def test_every_actor_may_join_a_sac_run() -> None:
    assert refusal_for_algorithm(hello_from_the_wire(), "sac") == ""
    assert refusal_for_algorithm(hello_from_the_wire(protocol=4), "sac") == ""


def test_a_normalized_sac_run_needs_an_actor_that_applies_the_statistics() -> None:
    assert refusal_for_algorithm(hello_from_the_wire(incarnation=1), "sac", normalize_obs=True) == (
        "this run normalizes observations: the actor must speak protocol version 4 "
        "(it sent a version-2 or version-3 hello)"
    )
    assert refusal_for_algorithm(hello_from_the_wire(protocol=4), "sac", normalize_obs=True) == ""
    assert refusal_for_algorithm(hello_from_the_wire(), "ppo", normalize_obs=True).startswith(
        "this run trains ppo:"
    )


def test_the_refusal_reply_stays_readable_by_the_older_actor() -> None:
    old = hello_from_the_wire()
    reply = HelloReply(
        run_id=old.run_id,
        actor_id=old.actor_id,
        accepted=False,
        reason=refusal_for_algorithm(old, "ppo"),
        weights_version=-1,
        learning_starts=0,
        use_sde_at_warmup=False,
        sde_sample_freq=-1,
    )
    assert wire(encode(reply))["v"] == 2


def test_an_unknown_algorithm_is_a_programming_error() -> None:
    with pytest.raises(ValueError, match="unknown algorithm 'dqn'"):
        refusal_for_algorithm(make_hello(), "dqn")


# -- the declarations themselves ---------------------------------------------------------------------


@dataclasses.dataclass
class Future:
    later: Annotated[int, Int(0), Since(SCHEMA_VERSION + 1)] = 0


@dataclasses.dataclass
class Ancient:
    early: Annotated[int, Int(0), Since(2)] = 0


def test_a_since_outside_the_versions_read_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    for cls in (Future, Ancient):
        monkeypatch.setattr(messages, "MESSAGE_TYPES", {"x": cls})
        with pytest.raises(TypeError, match=rf"Since\(\d\) must lie in 3 \.\. {SCHEMA_VERSION}"):
            messages._check_since_declarations()
