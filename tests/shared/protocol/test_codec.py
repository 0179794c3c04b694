"""Wire codec: round trips of every message and every way decode must reject its input."""

from __future__ import annotations

import dataclasses
import math
import pickle
import re
import timeit
from collections.abc import Callable
from typing import Any, cast

import msgpack
import numpy as np
import pytest
from steady_shared.protocol import codec
from steady_shared.protocol.codec import (
    DEFAULT_MAX_BYTES,
    ERROR_KINDS,
    ProtocolError,
    check_batch_against_spaces,
    decode,
    encode,
)
from steady_shared.protocol.messages import (
    MESSAGE_TYPES,
    OLDEST_SCHEMA_VERSION,
    TYPE_NAMES,
    ActorHello,
    BoxSpace,
    Command,
    EpisodeReport,
    HelloReply,
    LearnerStatus,
    Message,
    PolicyWeights,
    TransitionBatch,
    fields_at,
)

RUN = "run-1"
ACTOR = "actor-0"
OBS_DIM = 26
ACT_DIM = 6


# --------------------------------------------------------------------------------------------------
# Sample messages
# --------------------------------------------------------------------------------------------------


def obs_space() -> BoxSpace:
    return BoxSpace.of(np.full(OBS_DIM, -np.inf), np.full(OBS_DIM, np.inf))


def act_space() -> BoxSpace:
    return BoxSpace.of(-np.ones(ACT_DIM), np.ones(ACT_DIM))


def make_hello(**overrides: Any) -> ActorHello:
    fields: dict[str, Any] = dict(
        run_id=RUN,
        actor_id=ACTOR,
        observation_space=obs_space(),
        action_space=act_space(),
        control_hz=50.0,
        exploration="gsde",
        sde_sample_freq=4,
        seed=123,
    )
    return ActorHello(**(fields | overrides))


def make_reply(**overrides: Any) -> HelloReply:
    fields: dict[str, Any] = dict(
        run_id=RUN,
        actor_id=ACTOR,
        accepted=True,
        reason="",
        weights_version=-1,
        learning_starts=1000,
        use_sde_at_warmup=False,
        sde_sample_freq=-1,
    )
    return HelloReply(**(fields | overrides))


def make_batch(n: int = 4, obs_shape: tuple[int, ...] = (OBS_DIM,), act_dim: int = ACT_DIM, **overrides: Any):
    rng = np.random.default_rng(n)
    fields: dict[str, Any] = dict(
        run_id=RUN,
        actor_id=ACTOR,
        seq=7,
        policy_version=3,
        observations=rng.standard_normal((n, *obs_shape)).astype(np.float32),
        actions=rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
        rewards=rng.standard_normal(n).astype(np.float32),
        next_observations=rng.standard_normal((n, *obs_shape)).astype(np.float32),
        terminated=np.arange(n) % 3 == 2,
        truncated=np.arange(n) == n - 1,
    )
    return TransitionBatch(**(fields | overrides))


def make_weights(**overrides: Any) -> PolicyWeights:
    rng = np.random.default_rng(1)
    fields: dict[str, Any] = dict(
        run_id=RUN,
        version=5,
        num_timesteps=10_000,
        n_updates=9_000,
        arrays={
            "latent.0.weight": rng.standard_normal((64, OBS_DIM)).astype(np.float32),
            "latent.0.bias": np.zeros(64, np.float32),
            "mu.weight": rng.standard_normal((ACT_DIM, 64)).astype(np.float32),
            "log_std": np.float32(-2.0) * np.ones((64, ACT_DIM), np.float32),
            "scalar": np.array(1.5, np.float32),
            "empty": np.zeros((0, 3), np.float32),
        },
        config={
            "net_arch": [64],
            "activation": "relu",
            "squash_output": True,
            "log_std_init": -3.0,
            "latent_dim": 64,
            "nothing": [],
        },
    )
    return PolicyWeights(**(fields | overrides))


def make_report(**overrides: Any) -> EpisodeReport:
    fields: dict[str, Any] = dict(
        run_id=RUN,
        actor_id=ACTOR,
        seq=0,
        policy_version=-1,
        episode=0,
        steps_total=1000,
        length=1000,
        episode_return=-12.5,
        continuity_cost=0.25,
        deterministic=False,
        achieved_hz=49.9,
        jitter_p99_ms=0.8,
        dropped_batches=0,
    )
    return EpisodeReport(**(fields | overrides))


def make_command(**overrides: Any) -> Command:
    fields: dict[str, Any] = dict(run_id=RUN, command="stop", reason="training finished")
    return Command(**(fields | overrides))


def make_status(**overrides: Any) -> LearnerStatus:
    fields: dict[str, Any] = dict(
        run_id=RUN,
        seq=3,
        num_timesteps=5000,
        total_timesteps=100_000,
        n_updates=4000,
        weights_version=12,
        episodes=5,
        counters={"transport/lost": 2, "transport/rejected/dtype": 0, "delta": -1},
        metrics={"rollout/ep_rew_mean": -150.5, "learner/owed_updates": 0.0},
    )
    return LearnerStatus(**(fields | overrides))


FACTORIES: dict[str, Callable[..., Message]] = {
    "actor_hello": make_hello,
    "hello_reply": make_reply,
    "transition_batch": make_batch,
    "policy_weights": make_weights,
    "episode_report": make_report,
    "command": make_command,
    "learner_status": make_status,
}


# --------------------------------------------------------------------------------------------------
# Helpers to forge wire messages that encode() would refuse to produce
# --------------------------------------------------------------------------------------------------


def wire_of(msg: Message) -> dict[str, Any]:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def arr(a: np.ndarray) -> dict[str, Any]:
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}


def batch_wire(**arrays: np.ndarray) -> dict[str, Any]:
    wire = wire_of(make_batch())
    wire.update({name: arr(value) for name, value in arrays.items()})
    return wire


def rejected(data: Any, kind: str, *needles: str, **kwargs: Any) -> ProtocolError:
    with pytest.raises(ProtocolError) as info:
        decode(data, **kwargs)
    error = info.value
    assert error.kind == kind, f"kind {error.kind!r} for: {error}"
    for needle in needles:
        assert needle in str(error), f"{needle!r} not in {str(error)!r}"
    return error


def at(path: tuple[Any, ...], value: Any) -> Callable[[dict[str, Any]], None]:
    """A mutation setting wire[path[0]][path[1]]... to value."""

    def mutate(wire: dict[str, Any]) -> None:
        target = wire
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return mutate


# --------------------------------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(FACTORIES))
def test_round_trip_every_message(name: str) -> None:
    msg = FACTORIES[name]()
    data = encode(msg)
    assert isinstance(data, bytes)
    back = decode(data)
    assert type(back) is type(msg)
    assert back == msg
    assert decode(data, expect=type(msg)) == msg


@pytest.mark.parametrize("name", list(FACTORIES))
def test_envelope_on_the_wire(name: str) -> None:
    # none of these samples uses a field a later version added, so they go out as version 2, unchanged
    wire = wire_of(FACTORIES[name]())
    assert wire["v"] == OLDEST_SCHEMA_VERSION == 2
    assert wire["type"] == name
    assert set(wire) == {"v", "type"} | fields_at(name, OLDEST_SCHEMA_VERSION)


def test_schema_table_matches_dataclasses() -> None:
    assert set(MESSAGE_TYPES) == set(codec._SCHEMAS)
    for name, cls in MESSAGE_TYPES.items():
        assert list(codec._SCHEMAS[name].fields) == [f.name for f in dataclasses.fields(cls)]
        assert TYPE_NAMES[cls] == name


@pytest.mark.parametrize("n", [1, 2, 64, 1000])
@pytest.mark.parametrize("obs_shape", [(OBS_DIM,), (3,), (2, 3, 4)])
def test_batch_round_trip_preserves_dtypes_and_shapes(n: int, obs_shape: tuple[int, ...]) -> None:
    batch = make_batch(n, obs_shape)
    back = decode(encode(batch), expect=TransitionBatch)
    assert back.size == n
    for field in ("observations", "actions", "rewards", "next_observations", "terminated", "truncated"):
        mine, theirs = getattr(batch, field), getattr(back, field)
        assert theirs.dtype == mine.dtype
        assert theirs.shape == mine.shape
        np.testing.assert_array_equal(theirs, mine)
    assert back.observations.shape == (n, *obs_shape)
    assert back.terminated.dtype == np.bool_


def test_batch_wire_arrays_are_raw_little_endian() -> None:
    batch = make_batch(3)
    wire = wire_of(batch)
    assert wire["observations"] == {
        "dtype": "<f4",
        "shape": [3, OBS_DIM],
        "data": batch.observations.astype("<f4").tobytes(),
    }
    assert wire["terminated"]["dtype"] == "|b1"
    assert wire["terminated"]["data"] == bytes(batch.terminated.astype(np.uint8))


def test_decoded_arrays_are_read_only_views() -> None:
    back = decode(encode(make_batch()), expect=TransitionBatch)
    for field in ("observations", "actions", "rewards", "next_observations", "terminated", "truncated"):
        assert not getattr(back, field).flags.writeable
    with pytest.raises(ValueError):
        back.rewards[0] = 1.0
    assert back.rewards.copy().flags.writeable


def test_hello_round_trip_keeps_infinite_bounds() -> None:
    space = BoxSpace.of([-np.inf, -1.0, 0.0], [np.inf, 1.0, np.inf])
    hello = make_hello(observation_space=space)
    back = decode(encode(hello), expect=ActorHello)
    assert back.observation_space == space
    assert np.isneginf(back.observation_space.low[0])
    assert np.isposinf(back.observation_space.high[2])
    assert back.observation_space.low.dtype == np.float32
    assert back.observation_space.shape == (3,)


def test_weights_round_trip_keeps_arrays_and_config_types() -> None:
    weights = make_weights()
    back = decode(encode(weights), expect=PolicyWeights)
    assert back == weights
    assert list(back.arrays) == list(weights.arrays)
    for name, value in weights.arrays.items():
        assert back.arrays[name].dtype == np.float32
        assert back.arrays[name].shape == value.shape
    assert back.config["squash_output"] is True
    assert type(back.config["latent_dim"]) is int
    assert type(back.config["log_std_init"]) is float
    assert back.config["net_arch"] == [64]


def test_weights_of_a_400_300_policy_fit_the_default_limit() -> None:
    arrays = {
        "l0.weight": np.zeros((400, OBS_DIM), np.float32),
        "l0.bias": np.zeros(400, np.float32),
        "l1.weight": np.zeros((300, 400), np.float32),
        "l1.bias": np.zeros(300, np.float32),
        "mu.weight": np.zeros((ACT_DIM, 300), np.float32),
        "mu.bias": np.zeros(ACT_DIM, np.float32),
        "log_std": np.zeros((300, ACT_DIM), np.float32),
    }
    data = encode(make_weights(arrays=arrays))
    assert 400_000 < len(data) < DEFAULT_MAX_BYTES
    assert decode(data, expect=PolicyWeights).arrays["l1.weight"].shape == (300, 400)


@pytest.mark.parametrize("accepted, reason", [(True, ""), (False, "observation space differs")])
def test_hello_reply_round_trip(accepted: bool, reason: str) -> None:
    reply = make_reply(accepted=accepted, reason=reason, weights_version=12)
    assert decode(encode(reply), expect=HelloReply) == reply


@pytest.mark.parametrize(
    "overrides",
    [
        dict(deterministic=True, policy_version=42, achieved_hz=0.0, jitter_p99_ms=0.0),
        dict(episode_return=0.0, continuity_cost=0.0, dropped_batches=3, length=1),
    ],
)
def test_episode_report_round_trip(overrides: dict[str, Any]) -> None:
    report = make_report(**overrides)
    assert decode(encode(report), expect=EpisodeReport) == report


@pytest.mark.parametrize("data_type", [bytes, bytearray, memoryview])
def test_decode_accepts_bytes_like(data_type: type) -> None:
    msg = make_command()
    assert decode(data_type(encode(msg))) == msg


def test_encode_accepts_numpy_scalars_and_int_floats() -> None:
    report = make_report(
        seq=np.int64(2),
        episode_return=np.float32(-1.5),
        achieved_hz=50,
        deterministic=np.bool_(True),
    )
    back = decode(encode(report), expect=EpisodeReport)
    assert back.seq == 2 and type(back.seq) is int
    assert back.episode_return == -1.5 and type(back.episode_return) is float
    assert back.achieved_hz == 50.0 and type(back.achieved_hz) is float
    assert back.deterministic is True


def test_encode_converts_big_endian_float32() -> None:
    batch = make_batch(2)
    big = dataclasses.replace(batch, observations=batch.observations.astype(">f4"))
    wire = wire_of(big)
    assert wire["observations"]["dtype"] == "<f4"
    np.testing.assert_array_equal(
        decode(encode(big), expect=TransitionBatch).observations, batch.observations
    )


def test_encode_handles_non_contiguous_arrays() -> None:
    batch = make_batch(4)
    strided = np.asfortranarray(batch.observations)
    back = decode(encode(dataclasses.replace(batch, observations=strided)), expect=TransitionBatch)
    np.testing.assert_array_equal(back.observations, batch.observations)


# --------------------------------------------------------------------------------------------------
# encode refuses what decode would refuse
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "msg, kind, needle",
    [
        (make_batch(observations=np.zeros((4, OBS_DIM))), "dtype", "transition_batch.observations"),
        (make_batch(terminated=np.zeros(4, np.float32)), "dtype", "transition_batch.terminated"),
        (
            make_batch(rewards=np.array([1, np.nan, 2, np.nan], np.float32)),
            "non_finite",
            "2 non-finite values",
        ),
        (make_batch(rewards=[0.0, 0.0, 0.0, 0.0]), "field", "expected a numpy array, got list"),
        (make_batch(seq=-1), "field", "transition_batch.seq"),
        (make_report(length=0), "field", "episode_report.length"),
        (make_hello(observation_space="box"), "field", "actor_hello.observation_space"),
        (make_command(command="restart"), "field", "command.command"),
        (make_reply(accepted=False), "field", "hello_reply.reason"),
        (make_weights(arrays={"w": np.zeros(3, np.float64)}), "dtype", "policy_weights.arrays['w']"),
    ],
)
def test_encode_validates(msg: Message, kind: str, needle: str) -> None:
    with pytest.raises(ProtocolError) as info:
        encode(msg)
    assert info.value.kind == kind
    assert needle in str(info.value)


def test_encode_rejects_non_messages() -> None:
    with pytest.raises(TypeError, match="protocol message"):
        encode(cast(Any, {"v": 1, "type": "command"}))


def test_encode_enforces_max_bytes() -> None:
    with pytest.raises(ProtocolError) as info:
        encode(make_weights(), max_bytes=1000)
    assert info.value.kind == "oversized"
    assert "exceeds the 1000-byte limit" in str(info.value)


# --------------------------------------------------------------------------------------------------
# Rejections: framing, envelope, type
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(8))
def test_random_garbage_is_malformed(seed: int) -> None:
    garbage = np.random.default_rng(seed).integers(0, 256, 64, dtype=np.uint8).tobytes()
    rejected(garbage, "malformed")


@pytest.mark.parametrize("cut", [0, 1, 10, 100, -1])
def test_truncated_msgpack_is_malformed(cut: int) -> None:
    data = encode(make_batch())
    rejected(data[:cut], "malformed", "msgpack")


def test_trailing_bytes_are_malformed() -> None:
    rejected(encode(make_command()) + b"\x00", "malformed")


@pytest.mark.parametrize("value", [[1, 2, 3], 1, "command", None, b"raw", 1.5])
def test_msgpack_that_is_not_a_map_is_malformed(value: Any) -> None:
    rejected(pack(value), "malformed", "expected a map")


@pytest.mark.parametrize("value", ["text", 12, None, [1, 2]])
def test_non_bytes_input_is_malformed(value: Any) -> None:
    rejected(value, "malformed", "expected bytes")


def test_non_string_map_keys_are_malformed() -> None:
    rejected(pack({1: 2, "v": 1}), "malformed")


def test_ext_types_are_malformed() -> None:
    wire = wire_of(make_command())
    wire["reason"] = msgpack.ExtType(5, b"abc")
    rejected(pack(wire), "malformed")


def test_overlong_string_is_malformed() -> None:
    wire = wire_of(make_command())
    wire["reason"] = "x" * (codec.MAX_STR_LEN + 1)
    rejected(pack(wire), "malformed")


@pytest.mark.parametrize(
    "version, needle",
    [
        (9, "unknown schema version 9 (this peer speaks 2 to 7)"),
        (8, "unknown schema version 8 (this peer speaks 2 to 7)"),
        (1, "unknown schema version 1"),
        (0, "unknown schema version 0"),
        (-1, "unknown schema version -1"),
        ("1", "must be an int, got str"),
        (True, "must be an int, got bool"),
        (1.0, "must be an int, got float"),
    ],
)
def test_schema_version_is_checked(version: Any, needle: str) -> None:
    wire = wire_of(make_batch())
    wire["v"] = version
    rejected(pack(wire), "schema_version", needle)


def test_missing_schema_version() -> None:
    wire = wire_of(make_batch())
    del wire["v"]
    rejected(pack(wire), "schema_version", "'v'")


@pytest.mark.parametrize("type_name", ["transition", "TransitionBatch", "", 3, None])
def test_unknown_type(type_name: Any) -> None:
    wire = wire_of(make_batch())
    wire["type"] = type_name
    rejected(pack(wire), "unknown_type", "unknown message type")


def test_missing_type() -> None:
    wire = wire_of(make_batch())
    del wire["type"]
    rejected(pack(wire), "unknown_type", "'type'")


@pytest.mark.parametrize("name", list(FACTORIES))
def test_expect_mismatch(name: str) -> None:
    other = TransitionBatch if name != "transition_batch" else PolicyWeights
    error = rejected(encode(FACTORIES[name]()), "unknown_type", expect=other)
    assert str(error) == f"expected a {TYPE_NAMES[other]} message, got a {name} message"


def test_expect_must_be_a_message_class() -> None:
    with pytest.raises(TypeError, match="message class"):
        decode(encode(make_command()), expect=cast(Any, dict))


def test_oversized_is_checked_before_unpacking() -> None:
    # 0xc1 is never valid msgpack: had the decoder unpacked this, it would say "malformed".
    rejected(
        b"\xc1" * 3_000_000,
        "oversized",
        "message of 3000000 bytes exceeds the 1048576-byte limit",
        max_bytes=1_048_576,
    )
    rejected(b"\xc1" * (DEFAULT_MAX_BYTES + 1), "oversized", f"the {DEFAULT_MAX_BYTES}-byte limit")


def test_message_at_the_limit_is_accepted() -> None:
    data = encode(make_batch())
    assert decode(data, max_bytes=len(data)) == make_batch()
    rejected(data, "oversized", max_bytes=len(data) - 1)


# --------------------------------------------------------------------------------------------------
# Rejections: fields
# --------------------------------------------------------------------------------------------------

# every field of the version-2 samples (test_codec_versions covers what versions 3 and 4 added)
ALL_FIELDS = [
    (name, field.name)
    for name, cls in MESSAGE_TYPES.items()
    if name in FACTORIES
    for field in dataclasses.fields(cls)
    if field.name in fields_at(name, OLDEST_SCHEMA_VERSION)
]


@pytest.mark.parametrize("name, field", ALL_FIELDS)
def test_missing_field(name: str, field: str) -> None:
    wire = wire_of(FACTORIES[name]())
    del wire[field]
    rejected(pack(wire), "field", f"{name}: missing field '{field}'")


@pytest.mark.parametrize("name", list(FACTORIES))
def test_unknown_field(name: str) -> None:
    wire = wire_of(FACTORIES[name]())
    wire["priority"] = 1
    rejected(pack(wire), "field", f"{name}: unknown field 'priority'")


def test_several_missing_fields_are_all_named() -> None:
    wire = wire_of(make_command())
    del wire["reason"], wire["command"]
    rejected(pack(wire), "field", "missing fields 'command', 'reason'")


WRONG_TYPES = [
    ("transition_batch", "seq", True, "expected int, got bool"),
    ("transition_batch", "seq", 1.0, "expected int, got float"),
    ("transition_batch", "seq", "1", "expected int, got str"),
    ("transition_batch", "policy_version", None, "expected int, got nil"),
    ("transition_batch", "policy_version", False, "expected int, got bool"),
    ("episode_report", "dropped_batches", True, "expected int, got bool"),
    ("episode_report", "deterministic", 1, "expected bool, got int"),
    ("episode_report", "deterministic", 0, "expected bool, got int"),
    ("episode_report", "deterministic", "true", "expected bool, got str"),
    ("episode_report", "episode_return", 3, "expected float, got int"),
    ("episode_report", "episode_return", True, "expected float, got bool"),
    ("episode_report", "achieved_hz", "50", "expected float, got str"),
    ("actor_hello", "control_hz", 50, "expected float, got int"),
    ("actor_hello", "seed", True, "expected int, got bool"),
    ("actor_hello", "sde_sample_freq", 4.0, "expected int, got float"),
    ("actor_hello", "exploration", 1, "expected str, got int"),
    ("hello_reply", "accepted", 1, "expected bool, got int"),
    ("hello_reply", "reason", None, "expected str, got nil"),
    ("hello_reply", "weights_version", True, "expected int, got bool"),
    ("hello_reply", "use_sde_at_warmup", 0, "expected bool, got int"),
    ("hello_reply", "learning_starts", 1.0, "expected int, got float"),
    ("learner_status", "num_timesteps", True, "expected int, got bool"),
    ("learner_status", "counters", [], "expected a map, got list"),
    ("learner_status", "metrics", None, "expected a map, got nil"),
    ("policy_weights", "version", True, "expected int, got bool"),
    ("policy_weights", "num_timesteps", 1.5, "expected int, got float"),
    ("policy_weights", "arrays", [], "expected a map of arrays, got list"),
    ("policy_weights", "config", [], "expected a map, got list"),
    ("command", "reason", b"bytes", "expected str, got bytes"),
    ("command", "run_id", 5, "expected str, got int"),
    ("command", "command", None, "expected str, got nil"),
]


@pytest.mark.parametrize("name, field, value, needle", WRONG_TYPES)
def test_wrong_python_type(name: str, field: str, value: Any, needle: str) -> None:
    wire = wire_of(FACTORIES[name]())
    wire[field] = value
    rejected(pack(wire), "field", f"{name}.{field}: {needle}")


OUT_OF_RANGE = [
    ("transition_batch", "seq", -1),
    ("transition_batch", "policy_version", -2),
    ("transition_batch", "seq", 2**63),
    ("episode_report", "seq", -1),
    ("episode_report", "policy_version", -2),
    ("episode_report", "episode", -1),
    ("episode_report", "steps_total", -5),
    ("episode_report", "length", 0),
    ("episode_report", "dropped_batches", -1),
    ("episode_report", "continuity_cost", -0.5),
    ("episode_report", "achieved_hz", -1.0),
    ("episode_report", "jitter_p99_ms", -0.1),
    ("actor_hello", "control_hz", -50.0),
    ("actor_hello", "control_hz", -1e-9),
    ("actor_hello", "sde_sample_freq", -2),
    ("actor_hello", "seed", -1),
    ("actor_hello", "seed", 2**32),
    ("hello_reply", "weights_version", -2),
    ("hello_reply", "learning_starts", -1),
    ("hello_reply", "sde_sample_freq", -2),
    ("learner_status", "seq", -1),
    ("learner_status", "total_timesteps", -1),
    ("learner_status", "weights_version", -2),
    ("learner_status", "episodes", -1),
    ("policy_weights", "version", -1),
    ("policy_weights", "n_updates", -1),
]


@pytest.mark.parametrize("name, field, value", OUT_OF_RANGE)
def test_value_out_of_range(name: str, field: str, value: Any) -> None:
    wire = wire_of(FACTORIES[name]())
    wire[field] = value
    rejected(pack(wire), "field", f"{name}.{field}: must be")


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize(
    "name, field",
    [
        ("episode_report", "episode_return"),
        ("episode_report", "continuity_cost"),
        ("episode_report", "achieved_hz"),
        ("episode_report", "jitter_p99_ms"),
        ("actor_hello", "control_hz"),
    ],
)
def test_non_finite_scalars(name: str, field: str, value: float) -> None:
    wire = wire_of(FACTORIES[name]())
    wire[field] = value
    rejected(pack(wire), "non_finite", f"{name}.{field}: non-finite value")


def test_float32_encoded_scalars_are_accepted() -> None:
    wire = wire_of(make_report())
    packer = msgpack.Packer(use_bin_type=True, use_single_float=True)
    back = decode(packer.pack(wire), expect=EpisodeReport)
    assert back.achieved_hz == pytest.approx(49.9, rel=1e-6)


@pytest.mark.parametrize("bad_id", ["", "a b", "a/b", "x" * 65, "run*", "ünï", "a\n", "$x", "a#b"])
@pytest.mark.parametrize(
    "name, field",
    [
        ("transition_batch", "run_id"),
        ("transition_batch", "actor_id"),
        ("actor_hello", "actor_id"),
        ("actor_hello", "exploration"),
        ("hello_reply", "actor_id"),
        ("policy_weights", "run_id"),
        ("episode_report", "actor_id"),
        ("command", "run_id"),
        ("learner_status", "run_id"),
    ],
)
def test_bad_ids(name: str, field: str, bad_id: str) -> None:
    wire = wire_of(FACTORIES[name]())
    wire[field] = bad_id
    rejected(pack(wire), "field", f"{name}.{field}: invalid id")


def test_longest_valid_id_is_accepted() -> None:
    batch = make_batch(actor_id="a" * 64, run_id="A.b-c_9")
    assert decode(encode(batch)) == batch


@pytest.mark.parametrize("command", ["start", "STOP", "", "stop "])
def test_unknown_command(command: str) -> None:
    wire = wire_of(make_command())
    wire["command"] = command
    rejected(pack(wire), "field", "command.command: unknown command")


@pytest.mark.parametrize(
    "accepted, reason, needle",
    [(True, "but why", "must be empty when accepted"), (False, "", "must explain a refusal")],
)
def test_hello_reply_reason_must_match_accepted(accepted: bool, reason: str, needle: str) -> None:
    wire = wire_of(make_reply())
    wire.update(accepted=accepted, reason=reason)
    rejected(pack(wire), "field", f"hello_reply.reason: {needle}")


# --------------------------------------------------------------------------------------------------
# Rejections: arrays
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, dtype, needle",
    [
        ("observations", np.float64, "expected dtype float32, got float64"),
        ("observations", np.float16, "expected dtype float32, got float16"),
        ("observations", ">f4", "expected dtype float32, got float32 ('>f4'); the wire dtype must be '<f4'"),
        ("actions", np.int32, "expected dtype float32, got int32"),
        ("rewards", np.float64, "expected dtype float32, got float64"),
        ("next_observations", np.float64, "expected dtype float32, got float64"),
        ("terminated", np.float32, "expected dtype bool, got float32"),
        ("truncated", np.uint8, "expected dtype bool, got uint8"),
    ],
)
def test_wrong_dtype(field: str, dtype: Any, needle: str) -> None:
    batch = make_batch()
    wire = batch_wire(**{field: getattr(batch, field).astype(dtype)})
    rejected(pack(wire), "dtype", f"transition_batch.{field}: {needle}")


@pytest.mark.parametrize("dtype", [5, None, "float32", "f4", "=f4", "nonsense"])
def test_dtype_must_be_the_exact_wire_string(dtype: Any) -> None:
    wire = wire_of(make_batch())
    wire["rewards"]["dtype"] = dtype
    rejected(pack(wire), "dtype", "transition_batch.rewards: expected dtype float32")


def test_bool_data_must_be_zero_or_one() -> None:
    wire = wire_of(make_batch(4))
    wire["terminated"]["data"] = b"\x00\x01\x02\x00"
    rejected(pack(wire), "dtype", "transition_batch.terminated: bool data")


@pytest.mark.parametrize(
    "mutation, needle",
    [
        (at(("observations", "data"), b"\x00" * 100), "data has 100 bytes"),
        (at(("observations", "shape"), [4, OBS_DIM + 1]), "needs"),
        (at(("rewards", "shape"), [5]), "needs 20"),
        (at(("observations", "shape"), [-4, -OBS_DIM]), "must hold ints"),
        (at(("observations", "shape"), [4, 26.0]), "must hold ints"),
        (at(("observations", "shape"), [4, True]), "must hold ints"),
        (at(("observations", "shape"), [4, 2**40]), "must hold ints"),
        (at(("observations", "shape"), "4,26"), "shape must be a list"),
        (at(("observations", "shape"), [1] * 33), "dimensions exceed"),
    ],
)
def test_shape_and_data_length(mutation: Callable[[dict[str, Any]], None], needle: str) -> None:
    wire = wire_of(make_batch(4))
    mutation(wire)
    error = rejected(pack(wire), "shape", needle)
    assert str(error).startswith("transition_batch.")


@pytest.mark.parametrize(
    "mutation, needle",
    [
        (at(("observations",), [[0.0] * OBS_DIM]), "expected an array map"),
        (at(("observations",), b"\x00" * 16), "expected an array map"),
        (at(("observations", "data"), "text"), "observations.data: expected bin, got str"),
        (at(("observations", "order"), "C"), "unknown key(s) 'order'"),
    ],
)
def test_array_map_structure(mutation: Callable[[dict[str, Any]], None], needle: str) -> None:
    wire = wire_of(make_batch(4))
    mutation(wire)
    rejected(pack(wire), "field", "transition_batch.observations", needle)


def test_array_map_missing_key() -> None:
    wire = wire_of(make_batch(4))
    del wire["actions"]["shape"]
    rejected(pack(wire), "field", "transition_batch.actions: array map is missing 'shape'")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", ["observations", "actions", "rewards", "next_observations"])
def test_non_finite_array_values(field: str, bad: float) -> None:
    batch = make_batch(4)
    values = getattr(batch, field).copy()
    values.reshape(-1)[1] = bad
    rejected(
        pack(batch_wire(**{field: values})), "non_finite", f"transition_batch.{field}: 1 non-finite value"
    )


def test_non_finite_values_are_counted() -> None:
    rewards = np.array([1.0, np.nan, 2.0, np.inf], np.float32)
    error = rejected(pack(batch_wire(rewards=rewards)), "non_finite")
    assert str(error) == "transition_batch.rewards: 2 non-finite values"


def test_huge_finite_values_are_accepted() -> None:
    # Their squares overflow float32: the fast finiteness check must not reject them.
    obs = np.full((4, OBS_DIM), 3e38, np.float32)
    batch = make_batch(4, observations=obs)
    np.testing.assert_array_equal(decode(encode(batch), expect=TransitionBatch).observations, obs)


@pytest.mark.parametrize(
    "arrays, needle",
    [
        (dict(actions=np.zeros((3, ACT_DIM), np.float32)), "transition_batch.actions: 3 transitions"),
        (dict(rewards=np.zeros(5, np.float32)), "transition_batch.rewards: 5 transitions"),
        (dict(terminated=np.zeros(2, bool)), "transition_batch.terminated: 2 transitions"),
        (dict(truncated=np.zeros(8, bool)), "transition_batch.truncated: 8 transitions"),
        (
            dict(next_observations=np.zeros((3, OBS_DIM), np.float32)),
            "transition_batch.next_observations: 3 transitions",
        ),
        (
            dict(next_observations=np.zeros((4, OBS_DIM - 1), np.float32)),
            "transition_batch.next_observations: shape [4, 25] differs",
        ),
        (dict(rewards=np.zeros((4, 1), np.float32)), "transition_batch.rewards: expected 1-D"),
        (dict(terminated=np.zeros((4, 1), bool)), "transition_batch.terminated: expected 1-D"),
        (
            dict(observations=np.array(1.0, np.float32)),
            "transition_batch.observations: expected at least 1-D",
        ),
        (dict(actions=np.array(1.0, np.float32)), "transition_batch.actions: expected at least 1-D"),
    ],
)
def test_inconsistent_batch(arrays: dict[str, np.ndarray], needle: str) -> None:
    rejected(pack(batch_wire(**arrays)), "shape", needle)


def test_empty_batch() -> None:
    empty = make_batch(4)
    arrays = {
        "observations": np.zeros((0, OBS_DIM), np.float32),
        "actions": np.zeros((0, ACT_DIM), np.float32),
        "rewards": np.zeros(0, np.float32),
        "next_observations": np.zeros((0, OBS_DIM), np.float32),
        "terminated": np.zeros(0, bool),
        "truncated": np.zeros(0, bool),
    }
    rejected(pack(batch_wire(**arrays)), "shape", "transition_batch: empty batch")
    with pytest.raises(ProtocolError, match="empty batch"):
        encode(dataclasses.replace(empty, **arrays))


# --------------------------------------------------------------------------------------------------
# Rejections: spaces and weights
# --------------------------------------------------------------------------------------------------


def hello_wire(low: np.ndarray, high: np.ndarray, which: str = "observation_space") -> bytes:
    wire = wire_of(make_hello())
    wire[which] = {"low": arr(low), "high": arr(high)}
    return pack(wire)


@pytest.mark.parametrize("which", ["observation_space", "action_space"])
def test_space_with_nan_bound(which: str) -> None:
    low = np.array([0.0, np.nan, np.nan], np.float32)
    high = np.ones(3, np.float32)
    rejected(hello_wire(low, high, which), "non_finite", f"actor_hello.{which}.low: 2 NaN values")
    rejected(hello_wire(-high, low, which), "non_finite", f"actor_hello.{which}.high: 2 NaN values")


def test_space_with_low_above_high() -> None:
    low = np.array([0.0, 2.0, np.inf], np.float32)
    high = np.array([1.0, 1.0, np.inf], np.float32)
    rejected(hello_wire(low, high), "field", "actor_hello.observation_space: low > high at 1 position")


def test_space_bound_shapes_must_agree() -> None:
    rejected(
        hello_wire(np.zeros(3, np.float32), np.ones(4, np.float32), "action_space"),
        "shape",
        "actor_hello.action_space: low has shape [3], high has [4]",
    )


def test_space_bound_dtype() -> None:
    rejected(
        hello_wire(np.zeros(3), np.ones(3)),
        "dtype",
        "actor_hello.observation_space.low: expected dtype float32",
    )


@pytest.mark.parametrize(
    "value, needle",
    [
        ({"low": arr(np.zeros(3, np.float32))}, "box map is missing 'high'"),
        (
            {"low": arr(np.zeros(1, np.float32)), "high": arr(np.ones(1, np.float32)), "dtype": "<f4"},
            "unknown key(s) 'dtype'",
        ),
        ([0.0, 1.0], "expected a box map"),
    ],
)
def test_space_map_structure(value: Any, needle: str) -> None:
    wire = wire_of(make_hello())
    wire["action_space"] = value
    rejected(pack(wire), "field", "actor_hello.action_space", needle)


@pytest.mark.parametrize(
    "arrays, kind, needle",
    [
        ({}, "field", "policy_weights.arrays: must hold at least one array"),
        (
            {"w": arr(np.array([1.0, np.nan], np.float32))},
            "non_finite",
            "policy_weights.arrays['w']: 1 non-finite",
        ),
        ({"w": arr(np.zeros(2, np.float64))}, "dtype", "policy_weights.arrays['w']: expected dtype float32"),
        ({"w": [1.0, 2.0]}, "field", "policy_weights.arrays['w']: expected an array map"),
        ({"": arr(np.zeros(2, np.float32))}, "field", "policy_weights.arrays: keys must be str"),
        ({"x" * 257: arr(np.zeros(2, np.float32))}, "field", "policy_weights.arrays: keys must be str"),
        ({b"w": arr(np.zeros(2, np.float32))}, "field", "policy_weights.arrays: keys must be str"),
    ],
)
def test_bad_weight_arrays(arrays: dict[Any, Any], kind: str, needle: str) -> None:
    wire = wire_of(make_weights())
    wire["arrays"] = arrays
    rejected(pack(wire), kind, needle)


@pytest.mark.parametrize(
    "config, needle",
    [
        (
            {"net_arch": [64, True]},
            "policy_weights.config['net_arch']: a list value must hold only int64 ints",
        ),
        ({"net_arch": [64.0]}, "a list value must hold only int64 ints"),
        ({"net_arch": [2**63]}, "a list value must hold only int64 ints"),
        (
            {"nested": {"a": 1}},
            "policy_weights.config['nested']: expected str, int, float, bool or list of int",
        ),
        ({"none": None}, "got nil"),
        ({"blob": b"x"}, "got bytes"),
        ({"big": 2**63}, "policy_weights.config['big']: must be"),
        ({"": 1}, "policy_weights.config: keys must be str"),
    ],
)
def test_bad_config(config: dict[str, Any], needle: str) -> None:
    wire = wire_of(make_weights())
    wire["config"] = config
    rejected(pack(wire), "field", needle)


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_config_floats_must_be_finite(value: float) -> None:
    wire = wire_of(make_weights())
    wire["config"]["log_std_init"] = value
    rejected(pack(wire), "non_finite", "policy_weights.config['log_std_init']: non-finite value")


@pytest.mark.parametrize("dtype", ["x" * 5000, "f4," * 100, "V99999999999999999999", "(", "M8[xx]"])
def test_hostile_dtype_strings_are_reported_briefly(dtype: str) -> None:
    wire = wire_of(make_batch())
    wire["observations"]["dtype"] = dtype
    error = rejected(pack(wire), "dtype", "transition_batch.observations: expected dtype float32")
    assert len(str(error)) < 300


# --------------------------------------------------------------------------------------------------
# check_batch_against_spaces
# --------------------------------------------------------------------------------------------------


def test_batch_within_spaces_passes() -> None:
    check_batch_against_spaces(make_batch(8), obs_space(), act_space())


def test_observations_are_not_range_checked() -> None:
    tight = BoxSpace.of(np.zeros(OBS_DIM), np.zeros(OBS_DIM))
    batch = make_batch(4, observations=np.full((4, OBS_DIM), 1e6, np.float32))
    check_batch_against_spaces(batch, tight, act_space())


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (dict(observations=np.zeros((4, OBS_DIM + 1), np.float32)), "transition_batch.observations"),
        (dict(next_observations=np.zeros((4, 2, 13), np.float32)), "transition_batch.next_observations"),
        (
            dict(actions=np.zeros((4, ACT_DIM - 1), np.float32)),
            "transition_batch.actions: per-transition shape [5]",
        ),
        (dict(actions=np.zeros(4, np.float32)), "transition_batch.actions: per-transition shape []"),
    ],
)
def test_space_shape_mismatch(overrides: dict[str, Any], needle: str) -> None:
    with pytest.raises(ProtocolError) as info:
        check_batch_against_spaces(make_batch(4, **overrides), obs_space(), act_space())
    assert info.value.kind == "space_mismatch"
    assert needle in str(info.value)


@pytest.mark.parametrize("offset, ok", [(0.0, True), (5e-5, True), (1e-3, False), (1.0, False)])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_action_bounds_with_tolerance(offset: float, ok: bool, sign: float) -> None:
    actions = np.zeros((4, ACT_DIM), np.float32)
    actions[2, 3] = sign * (1.0 + offset)
    batch = make_batch(4, actions=actions)
    if ok:
        check_batch_against_spaces(batch, obs_space(), act_space())
        return
    with pytest.raises(ProtocolError) as info:
        check_batch_against_spaces(batch, obs_space(), act_space())
    assert info.value.kind == "space_mismatch"
    assert "transition_batch.actions: 1 value outside the action space bounds" in str(info.value)


def test_action_tolerance_is_configurable() -> None:
    actions = np.full((4, ACT_DIM), 1.05, np.float32)
    batch = make_batch(4, actions=actions)
    check_batch_against_spaces(batch, obs_space(), act_space(), action_tolerance=0.1)
    with pytest.raises(ProtocolError, match="24 values outside"):
        check_batch_against_spaces(batch, obs_space(), act_space(), action_tolerance=0.0)
    with pytest.raises(ValueError, match="action_tolerance"):
        check_batch_against_spaces(batch, obs_space(), act_space(), action_tolerance=-1.0)


def test_nan_actions_count_as_outside() -> None:
    actions = np.zeros((4, ACT_DIM), np.float32)
    actions[0, 0] = np.nan
    with pytest.raises(ProtocolError, match="1 value outside"):
        check_batch_against_spaces(make_batch(4, actions=actions), obs_space(), act_space())


def test_unbounded_action_space_accepts_anything_finite() -> None:
    free = BoxSpace.of(np.full(ACT_DIM, -np.inf), np.full(ACT_DIM, np.inf))
    batch = make_batch(4, actions=np.full((4, ACT_DIM), 1e30, np.float32))
    check_batch_against_spaces(batch, obs_space(), free)


# --------------------------------------------------------------------------------------------------
# ProtocolError, BoxSpace, equality
# --------------------------------------------------------------------------------------------------


def test_protocol_error_is_a_value_error_with_a_kind() -> None:
    error = ProtocolError("shape", "transition_batch: empty batch")
    assert isinstance(error, ValueError)
    assert error.kind == "shape"
    assert str(error) == "transition_batch: empty batch"
    again: ProtocolError = pickle.loads(pickle.dumps(error))
    assert (again.kind, str(again)) == ("shape", "transition_batch: empty batch")
    with pytest.raises(ValueError, match="unknown ProtocolError kind"):
        ProtocolError(cast(Any, "weird"), "x")
    assert {
        "malformed",
        "schema_version",
        "unknown_type",
        "field",
        "dtype",
        "shape",
        "non_finite",
        "oversized",
        "space_mismatch",
    } == ERROR_KINDS


def test_box_space_of_converts_and_freezes() -> None:
    space = BoxSpace.of(np.array([-1.0, 0.0]), [1, np.inf])
    assert space.low.dtype == np.float32 and space.high.dtype == np.float32
    assert space.shape == (2,)
    assert not space.low.flags.writeable
    assert space == BoxSpace.of([-1.0, 0.0], [1.0, np.inf])
    assert space != BoxSpace.of([-1.0, 0.0], [2.0, np.inf])
    assert space != "box"
    with pytest.raises(TypeError):
        hash(space)


def test_box_space_of_saturates_out_of_range_bounds() -> None:
    space = BoxSpace.of([-1e300], [1e300])
    assert np.isneginf(space.low[0]) and np.isposinf(space.high[0])


@pytest.mark.parametrize(
    "low, high, needle",
    [
        ([0.0, np.nan], [1.0, 1.0], "NaN"),
        ([0.0, 2.0], [1.0, 1.0], "low > high at 1 position"),
        ([0.0], [1.0, 1.0], "differ in shape"),
    ],
)
def test_box_space_rejects_bad_bounds(low: Any, high: Any, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        BoxSpace.of(low, high)


def test_box_space_constructor_requires_float32() -> None:
    with pytest.raises(ValueError, match="float32"):
        BoxSpace(low=np.zeros(2), high=np.ones(2))
    with pytest.raises(ValueError, match="float32"):
        BoxSpace(low=cast(Any, [0.0]), high=cast(Any, [1.0]))


def test_array_messages_compare_by_value_and_dtype() -> None:
    batch = make_batch(4)
    assert batch == make_batch(4)
    assert batch != dataclasses.replace(batch, seq=8)
    assert batch != dataclasses.replace(batch, rewards=batch.rewards + 1)
    assert batch != dataclasses.replace(batch, rewards=batch.rewards.astype(np.float64))
    assert batch != make_batch(5)
    assert make_weights() != make_weights(config={})
    assert make_hello() == make_hello()
    assert make_hello() != make_hello(action_space=BoxSpace.of(-2 * np.ones(ACT_DIM), 2 * np.ones(ACT_DIM)))


# --------------------------------------------------------------------------------------------------
# Performance
# --------------------------------------------------------------------------------------------------


def test_halfcheetah_batch_encode_decode_is_fast() -> None:
    batch = make_batch(64, (OBS_DIM,), ACT_DIM)

    def round_trip() -> None:
        decode(encode(batch), expect=TransitionBatch)

    per_call = min(timeit.repeat(round_trip, number=200, repeat=5)) / 200
    # Measured about 45 us on a shared 2-core machine; the bound leaves room for slow CI.
    assert per_call < 250e-6, f"{per_call * 1e6:.0f} us per encode+decode"


def test_unpaced_actor_declares_control_hz_zero() -> None:
    hello = make_hello(control_hz=0.0)
    assert decode(encode(hello), expect=ActorHello).control_hz == 0.0


def test_learner_status_metrics_may_be_non_finite() -> None:
    metrics = {"train/loss": float("nan"), "train/grad": float("inf"), "owed": np.float32(2)}
    status = make_status(metrics=metrics)
    back = decode(encode(status), expect=LearnerStatus)
    assert math.isnan(back.metrics["train/loss"])
    assert back.metrics["train/grad"] == float("inf")
    assert back.metrics["owed"] == 2.0 and type(back.metrics["owed"]) is float


@pytest.mark.parametrize(
    "field, value, needle",
    [
        ("counters", {"lost": 1.5}, "learner_status.counters['lost']: expected int, got float"),
        ("counters", {"lost": True}, "learner_status.counters['lost']: expected int, got bool"),
        ("counters", {"lost": 2**63}, "learner_status.counters['lost']: must be"),
        ("counters", {"": 1}, "learner_status.counters: keys must be str"),
        ("metrics", {"loss": 1}, "learner_status.metrics['loss']: expected float, got int"),
        ("metrics", {"loss": "1.0"}, "learner_status.metrics['loss']: expected float, got str"),
        ("metrics", {b"loss": 1.0}, "learner_status.metrics: keys must be str"),
    ],
)
def test_bad_status_maps(field: str, value: Any, needle: str) -> None:
    wire = wire_of(make_status())
    wire[field] = value
    rejected(pack(wire), "field", needle)


@pytest.mark.parametrize(
    "msg, needle",
    [
        (make_command(reason="x" * (codec.MAX_STR_LEN + 1)), "command.reason: longer than"),
        (make_command(reason="é" * (codec.MAX_STR_LEN // 2 + 1)), "command.reason: longer than"),
        (make_status(counters={f"c{i}": i for i in range(4097)}), "learner_status.counters: 4097 entries"),
        (make_weights(config={"net_arch": [1] * 4097}), "policy_weights.config['net_arch']: more than"),
    ],
)
def test_encode_refuses_what_exceeds_decode_limits(msg: Message, needle: str) -> None:
    with pytest.raises(ProtocolError, match=re.escape(needle)) as info:
        encode(msg)
    assert info.value.kind == "field"


def test_encode_output_within_limits_decodes() -> None:
    msg = make_command(reason="é" * (codec.MAX_STR_LEN // 2))
    assert decode(encode(msg)) == msg


# ---------------------------------------------------------------------------- schema 2 additions


def test_schema_2_fields_round_trip() -> None:
    reply = make_reply(exploration="ou", exploration_params={"sigma": 0.2, "order": 2, "on": True, "s": "x"})
    reply = dataclasses.replace(reply, eval_every_steps=1000, eval_episodes=3)
    assert decode(encode(reply)) == reply
    report = make_report(
        mean_abs_action_diff=0.5,
        reward_primary=-3.0,
        reward_penalty=1.5,
        noise_seed=7,
        noise_resamples=12,
        weights_timesteps=900,
        eval_at_step=1000,
    )
    assert decode(encode(report)) == report
    for command in ("stop", "pause", "resume", "estop"):
        msg = make_command(command=command, actor_id="a-1")
        assert decode(encode(msg)) == msg
    reseed = make_command(command="reseed", seed=42)
    assert decode(encode(reseed)) == reseed
    assert decode(encode(make_hello(role="eval"))).role == "eval"


@pytest.mark.parametrize(
    ("msg", "needle"),
    [
        (make_command(command="reseed"), "reseed command needs a seed"),
        (make_command(command="stop", seed=3), "every other one -1"),
        (make_command(actor_id="bad id"), "command.actor_id"),
        (make_hello(role="boss"), "unknown role"),
        (make_reply(exploration_params={"sigma": [1]}), "expected str, int, float or bool"),
        (make_reply(exploration="no such"), "hello_reply.exploration"),
        (make_report(mean_abs_action_diff=-1.0), "mean_abs_action_diff"),
        (make_report(reward_penalty=float("nan")), "reward_penalty"),
    ],
)
def test_schema_2_fields_are_validated(msg: Message, needle: str) -> None:
    with pytest.raises(ProtocolError, match=needle):
        encode(msg)
