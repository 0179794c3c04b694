"""Zenoh key expressions: formats, id validation and parsing actor ids back out of keys."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import pytest
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import is_valid_id

RUN = "run-1"
ACTOR = "actor-0"
BAD_IDS = ["", "a b", "a/b", "x" * 65, "*", "**", "a*", "a$b", "a?b", "a#b", "ünï", "a\n", "run/../x"]


@pytest.mark.parametrize(
    "build, expected",
    [
        (lambda k: k.prefix, "steady/run-1"),
        (lambda k: k.hello(), "steady/run-1/learner/hello"),
        (lambda k: k.transitions(ACTOR), "steady/run-1/actor/actor-0/transitions"),
        (lambda k: k.transitions_any(), "steady/run-1/actor/*/transitions"),
        (lambda k: k.episodes(ACTOR), "steady/run-1/actor/actor-0/episodes"),
        (lambda k: k.episodes_any(), "steady/run-1/actor/*/episodes"),
        (lambda k: k.weights(), "steady/run-1/weights"),
        (lambda k: k.weights_latest(), "steady/run-1/learner/weights"),
        (lambda k: k.commands(), "steady/run-1/command"),
        (lambda k: k.actor_alive(ACTOR), "steady/run-1/alive/actor/actor-0"),
        (lambda k: k.actors_alive_any(), "steady/run-1/alive/actor/*"),
        (lambda k: k.learner_alive(), "steady/run-1/alive/learner"),
        (lambda k: k.learner_status(), "steady/run-1/learner/status"),
    ],
)
def test_key_formats(build: Callable[[Keys], str], expected: str) -> None:
    assert build(Keys(RUN)) == expected


def test_keys_is_a_value() -> None:
    assert Keys(RUN) == Keys(run_id=RUN)
    assert Keys(RUN) != Keys("run-2")
    assert Keys(RUN).run_id == RUN
    assert len({Keys(RUN), Keys(RUN)}) == 1


def test_every_key_is_under_the_run_prefix_and_distinct() -> None:
    keys = Keys(RUN)
    built = [
        keys.hello(),
        keys.transitions(ACTOR),
        keys.episodes(ACTOR),
        keys.weights(),
        keys.weights_latest(),
        keys.commands(),
        keys.actor_alive(ACTOR),
        keys.learner_alive(),
        keys.learner_status(),
    ]
    assert len(set(built)) == len(built)
    assert all(key.startswith("steady/run-1/") for key in built)
    assert all("//" not in key and not key.endswith("/") for key in built)


@pytest.mark.parametrize("run_id", ["r", "A.b-c_9", "x" * 64, "2026-12-14_run.3"])
def test_valid_run_ids(run_id: str) -> None:
    assert Keys(run_id).hello() == f"steady/{run_id}/learner/hello"


@pytest.mark.parametrize("run_id", BAD_IDS)
def test_invalid_run_id(run_id: str) -> None:
    with pytest.raises(ValueError, match="invalid run id"):
        Keys(run_id)


@pytest.mark.parametrize("run_id", [None, 5, b"run-1"])
def test_run_id_must_be_a_str(run_id: object) -> None:
    with pytest.raises(ValueError, match="run id must be a str"):
        Keys(cast(Any, run_id))


@pytest.mark.parametrize("actor_id", BAD_IDS)
@pytest.mark.parametrize("method", ["transitions", "episodes", "actor_alive"])
def test_invalid_actor_id(method: str, actor_id: str) -> None:
    with pytest.raises(ValueError, match="invalid actor id"):
        getattr(Keys(RUN), method)(actor_id)


@pytest.mark.parametrize("actor_id", ["a", ACTOR, "robot.arm-2_left", "y" * 64])
@pytest.mark.parametrize("method", ["transitions", "episodes"])
def test_actor_from_key_round_trip(method: str, actor_id: str) -> None:
    keys = Keys(RUN)
    assert keys.actor_from_key(getattr(keys, method)(actor_id)) == actor_id


@pytest.mark.parametrize("actor_id", ["a", ACTOR, "y" * 64])
def test_actor_from_alive_key_round_trip(actor_id: str) -> None:
    keys = Keys(RUN)
    assert keys.actor_from_alive_key(keys.actor_alive(actor_id)) == actor_id


@pytest.mark.parametrize(
    "key",
    [
        "steady/run-2/actor/actor-0/transitions",  # another run
        "steady/run-1/actor/actor-0/alive",  # unknown stream
        "steady/run-1/actor/*/transitions",  # a wildcard, not a concrete key
        "steady/run-1/actor/a b/transitions",  # invalid actor id
        "steady/run-1/actor/actor-0/transitions/extra",
        "steady/run-1/actor/transitions",
        "other/run-1/actor/actor-0/transitions",
        "steady/run-1/learner/hello",
        "steady/run-1/alive/actor/actor-0",
        "steady/run-1/weights",
        "",
    ],
)
def test_actor_from_key_rejects_other_keys(key: str) -> None:
    with pytest.raises(ValueError, match="is not an actor key of run 'run-1'"):
        Keys(RUN).actor_from_key(key)


@pytest.mark.parametrize(
    "key",
    [
        "steady/run-2/alive/actor/actor-0",
        "steady/run-1/alive/learner",
        "steady/run-1/alive/actor/*",
        "steady/run-1/alive/actor/actor-0/x",
        "steady/run-1/actor/actor-0/transitions",
    ],
)
def test_actor_from_alive_key_rejects_other_keys(key: str) -> None:
    with pytest.raises(ValueError, match="is not an actor liveliness key of run 'run-1'"):
        Keys(RUN).actor_from_alive_key(key)


@pytest.mark.parametrize("value", [".", "..", "....."])
def test_ids_made_only_of_dots_are_refused(value: str) -> None:
    # ids name folders (runs/RUN, spool/ACTOR): "." and ".." would climb out of them
    assert not is_valid_id(value)
    with pytest.raises(ValueError, match="invalid run id"):
        Keys(value)
    assert is_valid_id(".hidden") and is_valid_id("v1.2")
