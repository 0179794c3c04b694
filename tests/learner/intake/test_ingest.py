"""The learner's ingest: admission, sequence accounting and every rejection, counted by kind."""

from dataclasses import replace
from typing import Any

import msgpack
import numpy as np
import pytest
from steady_learner.intake.bounds import ValueBounds
from steady_learner.intake.ingest import Ingest
from steady_shared.protocol.codec import encode
from steady_shared.protocol.messages import ActorHello, BoxSpace, EpisodeReport, TransitionBatch
from steady_shared.protocol.spaces import RunSpaces

OBS = BoxSpace.of(np.full(3, -np.inf), np.full(3, np.inf))
ACT = BoxSpace.of(np.full(1, -2.0), np.full(1, 2.0))


def hello(actor: str = "a0", run: str = "run", act: BoxSpace = ACT) -> bytes:
    return encode(
        ActorHello(
            run_id=run,
            actor_id=actor,
            observation_space=OBS,
            action_space=act,
            control_hz=0.0,
            exploration="gsde",
            sde_sample_freq=0,
            seed=1,
        )
    )


def batch(seq: int, actor: str = "a0", n: int = 4, run: str = "run", **override: np.ndarray) -> bytes:
    arrays: dict[str, Any] = {
        "observations": np.zeros((n, 3), np.float32),
        "actions": np.zeros((n, 1), np.float32),
        "rewards": np.ones(n, np.float32),
        "next_observations": np.zeros((n, 3), np.float32),
        "terminated": np.zeros(n, bool),
        "truncated": np.zeros(n, bool),
    }
    arrays.update(override)
    return encode(TransitionBatch(run_id=run, actor_id=actor, seq=seq, policy_version=-1, **arrays))


def _take(ingest: Ingest, payload: bytes, key_actor: str | None = None) -> TransitionBatch | None:
    return ingest.accept_batch(payload, key_actor).batch


@pytest.fixture
def ingest() -> Ingest:
    ingest = Ingest("run", max_message_bytes=1 << 20)
    admission = ingest.admit(hello())
    assert admission.reason == "" and admission.hello == ingest.actors["a0"]
    return ingest


def test_in_order_batches_are_accepted(ingest: Ingest) -> None:
    for seq in range(3):
        assert _take(ingest, batch(seq)) is not None
    assert ingest.counters["transport/transitions"] == 12
    assert ingest.counters["transport/lost"] == 0


def test_gaps_count_as_lost_until_the_late_batch_arrives(ingest: Ingest) -> None:
    assert _take(ingest, batch(0)) is not None
    assert _take(ingest, batch(3)) is not None
    assert ingest.counters["transport/lost"] == 2
    assert _take(ingest, batch(1)) is not None  # late, accepted once
    assert ingest.counters["transport/lost"] == 1
    assert ingest.counters["transport/late"] == 1
    assert _take(ingest, batch(1)) is None  # now a duplicate
    assert _take(ingest, batch(3)) is None
    assert ingest.counters["transport/duplicates"] == 2
    assert ingest.counters["transport/transitions"] == 12


def test_first_batch_after_zero_missing_counts_as_lost(ingest: Ingest) -> None:
    assert _take(ingest, batch(2)) is not None
    assert ingest.counters["transport/lost"] == 2


def test_actor_with_other_spaces_is_refused_and_the_run_keeps_its_spaces(ingest: Ingest) -> None:
    other = BoxSpace.of(np.full(1, -1.0), np.full(1, 1.0))
    admission = ingest.admit(hello("a1", act=other))
    assert admission.hello is not None and "differ" in admission.reason
    assert "a1" not in ingest.actors and ingest.action_space == ACT
    assert ingest.counters["transport/rejected/space_mismatch"] == 1


def test_declared_spaces_refuse_even_the_first_hello_that_differs() -> None:
    """Issue 15: without declared spaces the first accepted hello fixes them (any login could, and
    the real robot was then refused); with --spaces no hello can, and a checkpoint of other spaces
    is refused too."""
    declared = Ingest("run", max_message_bytes=1 << 20, spaces=RunSpaces(OBS, ACT))
    assert (declared.observation_space, declared.action_space) == (OBS, ACT)  # before any hello
    other = BoxSpace.of(np.full(1, -1.0), np.full(1, 1.0))
    first = declared.admit(hello("intruder", act=other))
    assert "differ from this run's declared" in first.reason and declared.action_space == ACT
    assert declared.admit(hello("a0")).reason == ""
    assert declared.counters["transport/rejected/space_mismatch"] == 1
    with pytest.raises(
        ValueError, match=r"not the run's declared --spaces: action \[1\] \(declared \[1\], bounds"
    ):
        declared.fix_spaces(OBS, other)
    trusting = Ingest("run", max_message_bytes=1 << 20)  # no declaration: the first hello decides
    assert trusting.admit(hello("intruder", act=other)).reason == ""
    assert "differ" in trusting.admit(hello("a0")).reason


@pytest.mark.parametrize(
    ("payload", "kind"),
    [
        (b"\xc1\xc1 not msgpack", "malformed"),
        (msgpack.packb([1, 2, 3]), "malformed"),
        (msgpack.packb({"v": 99, "type": "transition_batch"}), "schema_version"),
        (b"x" * 5000, "oversized"),
    ],
)
def test_undecodable_payloads_are_rejected_by_kind(ingest: Ingest, payload: bytes, kind: str) -> None:
    small = Ingest("run", max_message_bytes=4096)
    small.admit(hello())
    assert _take(small, payload) is None
    assert small.counters[f"transport/rejected/{kind}"] == 1


def test_wrong_shapes_non_finite_values_unknown_actors_and_other_runs_are_rejected(ingest: Ingest) -> None:
    cases = {
        "space_mismatch": batch(
            0, observations=np.zeros((4, 5), np.float32), next_observations=np.zeros((4, 5), np.float32)
        ),
        "unknown_actor": batch(0, actor="stranger"),
        "wrong_run": batch(0, run="other"),
    }
    for kind, payload in cases.items():
        assert _take(ingest, payload) is None, kind
        assert ingest.counters[f"transport/rejected/{kind}"] == 1, kind
    bad_actions = batch(1, actions=np.full((4, 1), 3.0, np.float32))
    assert _take(ingest, bad_actions) is None
    assert ingest.counters["transport/rejected/space_mismatch"] == 2
    # both were in sequence: refused for their content, they still advance the sequence (not lost)
    assert ingest.sequences["a0"].next_seq == 2
    assert ingest.counters["transport/rejected_transitions"] == 8
    nan_rewards = bytearray(batch(2))
    # flip one float32 reward (1.0 = 00 00 80 3f) into NaN without re-encoding (encode refuses NaN)
    where = nan_rewards.find(np.ones(4, np.float32).tobytes())
    nan_rewards[where : where + 4] = np.float32(np.nan).tobytes()
    assert _take(ingest, bytes(nan_rewards)) is None
    assert ingest.counters["transport/rejected/non_finite"] == 1
    # nothing accepted before is lost, and valid data still flows
    assert _take(ingest, batch(2)) is not None
    assert ingest.counters["transport/transitions"] == 4
    assert ingest.counters["transport/lost"] == 0


def test_reports_need_an_admitted_actor(ingest: Ingest) -> None:
    report = EpisodeReport(
        run_id="run",
        actor_id="a0",
        seq=0,
        policy_version=0,
        episode=1,
        steps_total=200,
        length=200,
        episode_return=-100.0,
        continuity_cost=1.0,
        deterministic=False,
        achieved_hz=30.0,
        jitter_p99_ms=0.2,
        dropped_batches=0,
    )
    assert ingest.accept_report(encode(report)) == report
    assert ingest.accept_report(encode(replace(report, actor_id="stranger"))) is None
    assert ingest.counters["transport/rejected/unknown_actor"] == 1


def test_restored_sequence_accounting_applies_at_hello() -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20)
    ingest.restore({"a0": {"next_seq": 10, "transitions": 40}})
    ingest.admit(hello())
    assert _take(ingest, batch(12)) is not None
    assert ingest.counters["transport/lost"] == 2


def test_a_batch_must_arrive_on_its_own_actors_key(ingest: Ingest) -> None:
    assert ingest.admit(hello("a1")).reason == ""
    assert _take(ingest, batch(0, actor="a1"), key_actor="a0") is None
    assert ingest.counters["transport/rejected/key_mismatch"] == 1
    assert _take(ingest, batch(0, actor="a1"), key_actor="a1") is not None


def test_sac_run_refuses_actions_outside_the_action_space(ingest: Ingest) -> None:
    assert _take(ingest, batch(0, actions=np.full((4, 1), 2.5, np.float32))) is None
    assert ingest.counters["transport/rejected/space_mismatch"] == 1


def test_on_policy_run_takes_unclipped_actions_but_bounds_their_magnitude() -> None:
    """PPO/A2C batches carry the Gaussian's unclipped samples: outside [-2, 2] is fine, beyond the
    run's max_abs_action is not (and a wrong shape still is a space mismatch)."""
    ingest = Ingest("run", max_message_bytes=1 << 20, bounds=ValueBounds(max_abs_action=10.0))
    assert ingest.admit(hello()).reason == ""
    unclipped = np.array([[2.5], [-3.0], [9.9], [0.0]], np.float32)
    stored = _take(ingest, batch(0, actions=unclipped))
    assert stored is not None and np.array_equal(stored.actions, unclipped)
    assert _take(ingest, batch(1, actions=np.full((4, 1), -10.5, np.float32))) is None
    assert ingest.counters["transport/rejected/out_of_bounds"] == 1
    assert _take(ingest, batch(2, actions=np.zeros((4, 2), np.float32))) is None
    assert ingest.counters["transport/rejected/space_mismatch"] == 1


def test_the_algorithm_can_refuse_a_hello() -> None:
    ingest = Ingest(
        "run", max_message_bytes=1 << 20, refusal=lambda h: f"{h.actor_id} speaks too old a protocol"
    )
    admission = ingest.admit(hello())
    assert admission.reason == "actor a0 refused: a0 speaks too old a protocol"
    assert ingest.counters["transport/rejected/algorithm_mismatch"] == 1 and "a0" not in ingest.actors
