"""End-to-end delivery against a fake learner peer on loopback (real Zenoh sessions): resend after a
cut, rewind on a gap, drop-oldest accounting on both sides, a version-2 learner, and an actor killed
with SIGKILL and restarted with the same spool directory."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from steady_actor.transport.link import ActorLink
from steady_shared.policies.actor_critic import ActorCriticConfig, ActorCriticPolicy
from steady_shared.policies.obs_normalization import ObsNormalizer, to_weights
from steady_shared.policies.sac_actor import PolicyConfig
from steady_shared.ports import free_port
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import (
    ActorHello,
    BatchAck,
    BoxSpace,
    Command,
    HelloReply,
    PolicyWeights,
    TransitionBatch,
)
from steady_shared.zenoh.session import ZenohSettings, open_session

from tests.waiting import wait_until

RUN = "run"
V2_REASON = "hello rejected: unknown schema version 3 (this peer speaks 2)"
V3_REASON = "hello rejected: unknown schema version 4 (this peer speaks 3)"


class FakeLearner:
    """Answers hellos and stores batches strictly in order per (actor, incarnation), acknowledging
    them with BatchAck the way docs/protocol.md says a version-3 learner does. `mode` "v3", "v2"
    (replies without incarnation, never acks), "old" (refuses a version-3 hello as a version-2
    learner does) or "no-v4" (refuses a version-4 hello as a version-3 learner does). `algorithm`
    is the run's (ppo and a2c replies carry rollout_steps 4). `cut` drops every batch unseen and
    sends no acks; `drop_once` drops those seqs the first time they arrive."""

    def __init__(self, port: int, *, mode: str = "v3", weights_version: int = 0) -> None:
        self.keys = Keys(RUN)
        self.mode, self.weights_version = mode, weights_version
        self.algorithm = "sac"
        self.session = open_session(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)))
        self.lock = threading.Lock()
        self.cut = False
        self.drop_once: set[int] = set()
        self.incarnation: dict[str, int] = {}
        self.next_seq: dict[str, int] = {}
        self.stored: list[tuple[int, int, str]] = []
        """(incarnation, seq, sha1 of the observations) of every stored batch, in order."""
        self.seen_in_cut: dict[int, str] = {}
        self.seen: dict[int, str] = {}
        """The first digest of every seq that arrived, stored or not."""
        self.hellos: list[ActorHello] = []
        self.duplicates = self.lost = self.out_of_order = 0
        self.batches_v2 = 0
        self._acks = self.session.declare_publisher(self.keys.ack("a0"))
        self._hello = self.session.declare_queryable(self.keys.hello(), self._on_hello)
        self._sub = self.session.declare_subscriber(self.keys.transitions_any(), self._on_batch)
        self.token: Any = self.session.liveliness().declare_token(self.keys.learner_alive())

    def restart_liveliness(self) -> None:
        self.token.undeclare()
        time.sleep(0.3)
        self.token = self.session.liveliness().declare_token(self.keys.learner_alive())

    def _on_hello(self, query: zenoh.Query) -> None:
        hello = decode(query.payload.to_bytes(), expect=ActorHello)  # type: ignore[union-attr]
        with self.lock:
            self.hellos.append(hello)
            if self.mode == "old" and hello.incarnation > 0:
                reply = self._reply("unknown", accepted=False, reason=V2_REASON)
            elif self.mode == "no-v4" and hello.protocol > 0:
                reply = self._reply("unknown", accepted=False, reason=V3_REASON)
            elif self.mode in ("v3", "no-v4") and hello.incarnation > 0:
                if self.incarnation.get(hello.actor_id) != hello.incarnation:
                    self.incarnation[hello.actor_id] = hello.incarnation
                    self.next_seq[hello.actor_id] = 0
                reply = self._reply(
                    hello.actor_id,
                    incarnation=hello.incarnation,
                    acked_seq=self.next_seq[hello.actor_id],
                )
            else:
                reply = self._reply(hello.actor_id)
        query.reply(self.keys.hello(), encode(reply))
        query.drop()

    def _reply(self, actor_id: str, *, accepted: bool = True, reason: str = "", **v3: int) -> HelloReply:
        return HelloReply(
            run_id=RUN,
            actor_id=actor_id,
            accepted=accepted,
            reason=reason,
            weights_version=self.weights_version,
            learning_starts=10**9,  # an actor process explores at random and needs no weights
            use_sde_at_warmup=False,
            sde_sample_freq=-1,
            algorithm=self.algorithm if accepted else "sac",
            rollout_steps=4 if accepted and self.algorithm != "sac" else 0,
            **v3,
        )

    def _on_batch(self, sample: zenoh.Sample) -> None:
        batch = decode(sample.payload.to_bytes(), expect=TransitionBatch)
        digest = hashlib.sha1(batch.observations.tobytes()).hexdigest()
        with self.lock:
            self.seen.setdefault(batch.seq, digest)
            if self.cut:
                self.seen_in_cut.setdefault(batch.seq, digest)
                return
            if batch.seq in self.drop_once:
                self.drop_once.discard(batch.seq)
                return
            if batch.incarnation == 0:
                self.batches_v2 += 1
                self.stored.append((0, batch.seq, digest))
                return
            if batch.incarnation != self.incarnation.get(batch.actor_id):
                return
            expected = self.next_seq[batch.actor_id]
            gap = False
            if batch.seq > expected and batch.oldest_held > expected:
                self.lost += batch.oldest_held - expected
                expected = batch.oldest_held
            if batch.seq == expected:
                self.stored.append((batch.incarnation, batch.seq, digest))
                expected += 1
            elif batch.seq < expected:
                self.duplicates += 1
            else:
                self.out_of_order += 1
                gap = True
            self.next_seq[batch.actor_id] = expected
            ack = BatchAck(
                run_id=RUN, actor_id=batch.actor_id, incarnation=batch.incarnation, next_seq=expected, gap=gap
            )
        self._acks.put(encode(ack))

    def seqs(self) -> list[int]:
        with self.lock:
            return [seq for _, seq, _ in self.stored]

    def publish_weights(self, payload: bytes) -> None:
        self.session.put(self.keys.weights(), payload)

    def command(self, command: str) -> None:
        self.session.put(
            self.keys.commands(),
            encode(Command(run_id=RUN, command=command, reason="test", actor_id="", seed=-1)),
        )

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def learner(port: int) -> Iterator[FakeLearner]:
    fake = FakeLearner(port)
    try:
        yield fake
    finally:
        fake.close()


@pytest.fixture
def actor_session(port: int) -> Iterator[zenoh.Session]:
    session = open_session(ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        yield session
    finally:
        session.close()


def hello(**fields: Any) -> ActorHello:
    return ActorHello(
        run_id=RUN,
        actor_id="a0",
        observation_space=BoxSpace.of([-1.0] * 3, [1.0] * 3),
        action_space=BoxSpace.of([-2.0], [2.0]),
        control_hz=0.0,
        exploration="auto",
        sde_sample_freq=0,
        seed=0,
        **fields,
    )


def link(session: zenoh.Session, protocol: int = 0, **kwargs: Any) -> ActorLink:
    settings: dict[str, Any] = {"queue_capacity": 64, "ack_timeout_s": 0.3, **kwargs}
    actor = ActorLink(
        session,
        hello(protocol=protocol),
        action_low=np.array([-2.0], np.float32),
        action_high=np.array([2.0], np.float32),
        **settings,
    )
    actor.handshake(timeout_s=10)
    actor.start()
    return actor


def batch(k: int) -> TransitionBatch:
    n = 4
    return TransitionBatch(
        run_id=RUN,
        actor_id="a0",
        seq=0,
        policy_version=-1,
        observations=np.full((n, 3), k, np.float32),
        actions=np.zeros((n, 1), np.float32),
        rewards=np.zeros(n, np.float32),
        next_observations=np.full((n, 3), k + 1, np.float32),
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )


def balanced(stats: dict[str, Any]) -> bool:
    """The actor's accounting identity (docs/architecture.md, transport guarantees)."""
    numbered = stats["sent_transitions"] + stats["restored_transitions"]
    return numbered == (
        stats["acked_transitions"]
        + stats["released_transitions"]
        + stats["pending_transitions"]
        + stats["dropped_transitions"]
        - stats["handoff_dropped_transitions"]
    )


def send(actor: ActorLink, first: int, count: int, pause_s: float = 0.002) -> None:
    for k in range(first, first + count):
        actor.send(batch(k))
        time.sleep(pause_s)


def test_after_a_cut_every_batch_arrives_exactly_once_in_order(
    learner: FakeLearner, actor_session: zenoh.Session
) -> None:
    actor = link(actor_session)
    send(actor, 0, 20)
    wait_until(lambda: len(learner.seqs()) == 20, 10, "the first 20 batches")
    learner.cut = True  # a frozen router: batches vanish, no acks
    send(actor, 20, 15)
    wait_until(lambda: len(learner.seen_in_cut) == 15, 10, "the batches sent into the cut")
    assert actor.stats()["pending_batches"] == 15
    learner.cut = False  # nothing new is sent: only the ack timeout can bring 20..34 back
    wait_until(lambda: actor.stats()["pending_batches"] == 0, 10, "the held batches acknowledged")
    send(actor, 35, 5)
    wait_until(lambda: actor.stats()["pending_batches"] == 0, 10, "every batch acknowledged")
    assert learner.seqs() == list(range(40))
    assert learner.lost == 0
    stats = actor.stats()
    actor.close(flush_timeout_s=1)
    assert stats["sent_batches"] == 40 and stats["sent_transitions"] == 160
    assert stats["acked_transitions"] == 160 and stats["pending_transitions"] == 0
    assert stats["dropped_transitions"] == 0 and stats["ack_timeouts"] >= 1
    assert stats["resent_batches"] >= 15 and stats["queued"] == 0 and balanced(stats)


def test_a_gap_makes_the_actor_resend_at_once(learner: FakeLearner, actor_session: zenoh.Session) -> None:
    actor = link(actor_session, ack_timeout_s=30.0)  # only the gap ack can bring batch 5 back in time
    learner.drop_once = {5}
    send(actor, 0, 12)
    wait_until(lambda: len(learner.seqs()) == 12, 10, "all 12 batches")
    wait_until(lambda: actor.stats()["pending_batches"] == 0, 10, "the acks")
    stats = actor.stats()
    actor.close(flush_timeout_s=1)
    assert learner.seqs() == list(range(12)) and learner.out_of_order >= 1
    assert stats["gap_rewinds"] >= 1 and stats["ack_timeouts"] == 0 and stats["pending_batches"] == 0


def test_drops_of_a_full_spool_are_counted_on_both_sides(
    learner: FakeLearner, actor_session: zenoh.Session
) -> None:
    actor = link(actor_session, queue_capacity=5)
    learner.cut = True
    send(actor, 0, 12, pause_s=0.01)  # the spool holds 5: 0..6 are dropped, oldest_held moves to 7
    wait_until(lambda: len(learner.seen_in_cut) >= 12, 10, "the batches sent into the cut")
    learner.cut = False
    wait_until(lambda: actor.stats()["pending_batches"] == 0, 10, "the held batches acknowledged")
    stats = actor.stats()
    actor.close(flush_timeout_s=1)
    assert learner.seqs() == list(range(7, 12))
    assert stats["dropped_batches"] == 7 == learner.lost and stats["dropped_transitions"] == 28
    assert stats["sent_transitions"] == stats["acked_transitions"] + stats["dropped_transitions"]
    assert balanced(stats)


def test_drops_are_said_in_the_log_not_only_counted(
    learner: FakeLearner, actor_session: zenoh.Session, monkeypatch: pytest.MonkeyPatch, caplog: Any
) -> None:
    """An actor that outruns its link loses data the learner counts; its user is told too, at most
    every DROPS_REPORT_S, with how many since the last time (the increments add up to the counter)."""
    import re

    from steady_actor.transport import link as link_module

    monkeypatch.setattr(link_module, "DROPS_REPORT_S", 0.05)
    caplog.set_level("WARNING", logger=link_module.__name__)
    actor = link(actor_session, queue_capacity=5)
    learner.cut = True
    send(actor, 0, 12, pause_s=0.01)
    wait_until(lambda: len(learner.seen_in_cut) >= 12, 10, "the batches sent into the cut")
    learner.cut = False

    def said() -> list[tuple[int, int]]:
        pattern = r"(\d+) transitions dropped before the learner acknowledged them \((\d+) in all\)"
        found = (re.search(pattern, r.getMessage()) for r in caplog.records)
        return [(int(m[1]), int(m[2])) for m in found if m]

    wait_until(lambda: bool(said()) and said()[-1][1] == 28, 10, "the drops said")
    stats = actor.stats()
    actor.close(flush_timeout_s=1)
    assert stats["dropped_transitions"] == 28 and sum(n for n, _ in said()) == 28


def test_a_batch_that_cannot_be_encoded_is_dropped_not_retried(
    learner: FakeLearner, actor_session: zenoh.Session
) -> None:
    actor = link(actor_session)
    send(actor, 0, 3)
    poisoned = batch(3)
    poisoned.rewards[1] = np.nan
    actor.send(poisoned)  # this used to jam the uplink: encode raised, the sender retried forever
    send(actor, 4, 3)
    wait_until(lambda: len(learner.seqs()) == 6, 10, "the 6 good batches")
    wait_until(lambda: actor.stats()["pending_batches"] == 0, 10, "the acks")
    stats = actor.stats()
    actor.close(flush_timeout_s=1)
    assert learner.seqs() == list(range(6))  # numbered without a hole: the learner waits for nothing
    assert stats["unsendable_batches"] == 1 and stats["unsendable_transitions"] == 4
    assert stats["sent_batches"] == 6 and stats["pending_batches"] == 0


def test_a_learner_that_cannot_read_version_4_is_greeted_again_without_protocol(
    port: int, actor_session: zenoh.Session
) -> None:
    learner = FakeLearner(port, mode="no-v4")
    try:
        actor = link(actor_session, protocol=4)
        send(actor, 0, 3)
        wait_until(lambda: len(learner.seqs()) == 3, 10, "3 batches")
        stats = actor.stats()
        actor.close(flush_timeout_s=1)
        assert [h.protocol for h in learner.hellos][:2] == [4, 0]  # refused as 4, accepted as 3
        assert stats["acknowledged_delivery"] and actor.algorithm == "sac"
    finally:
        learner.close()


def actor_critic_weights(version: int, normalized: bool = False) -> bytes:
    rng = np.random.default_rng(version)
    config = ActorCriticConfig(activation="tanh", pi_arch=[4], vf_arch=[4], use_sde=True)
    arrays = {
        "pi.0.weight": rng.normal(size=(4, 3)).astype(np.float32),
        "pi.0.bias": np.zeros(4, np.float32),
        "vf.0.weight": rng.normal(size=(4, 3)).astype(np.float32),
        "vf.0.bias": np.zeros(4, np.float32),
        "mu.weight": rng.normal(size=(1, 4)).astype(np.float32),
        "mu.bias": np.zeros(1, np.float32),
        "value.weight": rng.normal(size=(1, 4)).astype(np.float32),
        "value.bias": np.zeros(1, np.float32),
        "log_std": np.full((4, 1), -1.0, np.float32),
    }
    normalizer = ObsNormalizer(np.ones(3, np.float32), np.full(3, 4.0, np.float32), 10.0, 1e-8)
    arrays, entries = to_weights(arrays, config.to_dict(), normalizer if normalized else None)
    return encode(
        PolicyWeights(
            run_id=RUN, version=version, num_timesteps=0, n_updates=0, arrays=arrays, config=entries
        )
    )


def test_a_ppo_run_builds_actor_critic_policies_with_their_normalizer(
    learner: FakeLearner, actor_session: zenoh.Session
) -> None:
    learner.algorithm = "ppo"
    actor = link(actor_session, protocol=4)
    try:
        assert actor.algorithm == "ppo" and actor.reply is not None and actor.reply.rollout_steps == 4
        learner.publish_weights(weights(1))  # SAC weights do not fit a PPO run
        wait_until(lambda: actor.rejected_weights == 1, 5, "the SAC weights refused")
        learner.publish_weights(actor_critic_weights(2, normalized=True))
        wait_until(lambda: actor._newest_version == 2, 5, "the actor-critic weights")
        ready = actor.take_weights()
        assert ready is not None and isinstance(ready.policy, ActorCriticPolicy)
        assert ready.normalizer is not None and ready.normalizer.clip == 10.0
        np.testing.assert_allclose(ready.normalizer(np.full(3, 3.0, np.float32)), np.ones(3), rtol=1e-6)
        learner.publish_weights(actor_critic_weights(3))
        wait_until(lambda: actor._newest_version == 3, 5, "weights without statistics")
        plain = actor.take_weights()
        assert plain is not None and plain.normalizer is None
    finally:
        actor.close(flush_timeout_s=0)


@pytest.mark.parametrize("mode", ["v2", "old"])
def test_a_version_2_learner_gets_version_2_batches_once_without_resending(
    port: int, actor_session: zenoh.Session, mode: str
) -> None:
    learner = FakeLearner(port, mode=mode)
    try:
        actor = link(actor_session)
        send(actor, 0, 10)
        wait_until(lambda: len(learner.seqs()) == 10, 10, "10 batches")
        time.sleep(0.5)  # longer than the ack timeout: nothing may be resent without acks
        stats = actor.stats()
        actor.close(flush_timeout_s=1)
        assert learner.seqs() == list(range(10)) and learner.batches_v2 == 10
        assert not stats["acknowledged_delivery"] and stats["resent_batches"] == 0
        assert stats["pending_batches"] == 0 and stats["acked_batches"] == 0 and balanced(stats)
        if mode == "old":  # refused as version 3, then said hello as version 2
            assert [h.incarnation for h in learner.hellos][-1] == 0
    finally:
        learner.close()


def test_a_restarted_learner_gets_what_it_had_not_acknowledged(
    learner: FakeLearner, actor_session: zenoh.Session
) -> None:
    actor = link(actor_session, ack_timeout_s=30.0)  # only the new hello reply can bring 4 and 5 back
    send(actor, 0, 4)
    wait_until(lambda: len(learner.seqs()) == 4, 10, "4 batches")
    learner.cut = True  # the learner dies with 4 and 5 in flight
    send(actor, 4, 2)
    wait_until(lambda: len(learner.seen_in_cut) == 2, 10, "4 and 5 sent")
    learner.cut = False
    learner.restart_liveliness()  # back, with 0..3 recovered: its hello reply says acked_seq 4
    wait_until(lambda: len(learner.seqs()) == 6, 10, "4 and 5 again after the new hello")
    stats = actor.stats()
    actor.close(flush_timeout_s=1)
    assert learner.seqs() == list(range(6)) and len(learner.hellos) == 2
    assert stats["ack_timeouts"] == 0 and stats["gap_rewinds"] == 0 and stats["resent_batches"] == 2


# -- weights ---------------------------------------------------------------------------------------
MARK = np.array([1234.5], np.float32)


def weights(version: int, obs_dim: int = 3) -> bytes:
    rng = np.random.default_rng(version % 1000)
    arrays = {
        "latent.0.weight": rng.normal(size=(8, obs_dim)).astype(np.float32),
        "latent.0.bias": np.zeros(8, np.float32),
        "mu.weight": rng.normal(size=(1, 8)).astype(np.float32),
        "mu.bias": MARK,
        "log_std": np.full((8, 1), -1.0, np.float32),
    }
    config = PolicyConfig(activation="relu", clip_mean=2.0, use_expln=False, full_std=True, net_arch=[8])
    return encode(
        PolicyWeights(
            run_id=RUN, version=version, num_timesteps=0, n_updates=0, arrays=arrays, config=config.to_dict()
        )
    )


def test_forged_weights_from_another_peer_are_refused_and_real_ones_installed(
    port: int, learner: FakeLearner, actor_session: zenoh.Session
) -> None:
    actor = link(actor_session)
    intruder = open_session(ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        time.sleep(0.3)  # let the intruder's routes settle
        intruder.put(Keys(RUN).weights(), weights(2**63 - 1))  # "take the robot over"
        wait_until(lambda: actor.rejected_weights == 1, 5, "the forged version refused")
        intruder.put(Keys(RUN).weights(), weights(5, obs_dim=4))  # a policy for another robot
        wait_until(lambda: actor.rejected_weights == 2, 5, "the wrongly shaped weights refused")
        raw = weights(6)
        assert raw.count(MARK.tobytes()) == 1
        intruder.put(Keys(RUN).weights(), raw.replace(MARK.tobytes(), np.float32(np.nan).tobytes()))
        wait_until(lambda: actor.rejected_weights == 3, 5, "the NaN weights refused")
        assert actor.take_weights() is None
        learner.publish_weights(weights(1))
        wait_until(lambda: actor._newest_version == 1, 5, "the learner's weights")
        ready = actor.take_weights()
        assert ready is not None and ready[1].version == 1
    finally:
        intruder.close()
        actor.close(flush_timeout_s=0)


@pytest.mark.parametrize("restarted_at", [3, -1], ids=["older-checkpoint", "nothing-published"])
def test_a_restarted_learner_with_lower_versions_is_followed(
    learner: FakeLearner, actor_session: zenoh.Session, restarted_at: int
) -> None:
    learner.weights_version = 50
    actor = link(actor_session)
    learner.publish_weights(weights(50))
    wait_until(lambda: actor.take_weights() is not None, 5, "version 50")
    learner.weights_version = restarted_at  # restarted from an older checkpoint, or from none
    learner.restart_liveliness()
    wait_until(lambda: actor.weights_resets == 1, 5, "the re-hello")
    new = restarted_at + 1
    learner.publish_weights(weights(new))
    wait_until(lambda: actor._newest_version == new, 5, f"version {new} installed")
    ready = actor.take_weights()
    actor.close(flush_timeout_s=0)
    assert ready is not None and ready[1].version == new and actor.rejected_weights == 0


# -- a real actor process, killed and restarted ---------------------------------------------------
def start_actor(port: int, tmp_path: Path, spool: Path, name: str) -> subprocess.Popen[bytes]:
    log = open(tmp_path / f"{name}.log", "wb")  # noqa: SIM115 - closed when the process ends
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "steady_actor.main",
            "--run-id",
            RUN,
            "--actor-id",
            "a0",
            "--env",
            "Pendulum-v1",
            "--zenoh-connect",
            f"tcp/127.0.0.1:{port}",
            "--control-hz",
            "200",
            "--batch-size",
            "8",
            "--spool-dir",
            str(spool),
            "--ack-timeout-s",
            "0.5",
            "--summary-file",
            str(tmp_path / f"{name}.json"),
            "--hello-timeout-s",
            "30",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


@pytest.mark.process
@pytest.mark.parametrize("cut", [True, False], ids=["during-a-cut", "while-acknowledged"])
def test_an_actor_killed_and_restarted_with_its_spool_loses_nothing(
    port: int, learner: FakeLearner, tmp_path: Path, cut: bool
) -> None:
    spool = tmp_path / "spool"
    first = start_actor(port, tmp_path, spool, "first")
    try:
        wait_until(lambda: len(learner.seqs()) >= 10, 60, "the first actor's batches")
        if cut:
            learner.cut = True  # the next batches are held (and spooled), never acknowledged
            wait_until(lambda: len(learner.seen_in_cut) >= 10, 30, "batches sent into the cut")
        else:
            time.sleep(0.5)  # killed mid-stream, with acks flowing
        first.send_signal(signal.SIGKILL)
        first.wait(10)
    finally:
        if first.poll() is None:
            first.kill()
    with learner.lock:
        seen_at_kill = dict(learner.seen)
        learner.cut = False
    second = start_actor(port, tmp_path, spool, "second")
    try:
        top = max(seen_at_kill)
        wait_until(lambda: len(learner.seqs()) > top + 10, 60, "the restarted actor's batches")
        learner.command("stop")
        assert second.wait(30) == 0, (tmp_path / "second.log").read_text()[-2000:]
    finally:
        if second.poll() is None:
            second.kill()
    summary = json.loads((tmp_path / "second.json").read_text())
    stored = learner.stored
    assert [seq for _, seq, _ in stored] == list(range(len(stored)))  # every number, once, in order
    assert len({inc for inc, _, _ in stored}) == 1  # the restart kept its incarnation
    by_seq = {seq: digest for _, seq, digest in stored}
    # everything the first process published is stored with that very data (never renumbered)
    assert all(by_seq[seq] == digest for seq, digest in seen_at_kill.items())
    assert learner.lost == 0 and (summary["restored_batches"] >= 1 or not cut)
    assert summary["pending_batches"] == 0 and summary["dropped_batches"] == 0 and balanced(summary)
    assert not list(spool.glob("*.batch"))  # all acknowledged, all deleted
