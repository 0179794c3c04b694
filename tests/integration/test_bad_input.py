"""Bad input from the network is rejected with a reason, counted by kind, and the learner keeps running
with everything it accepted. The bad peer here is a raw Zenoh session in the test process."""

import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import (
    ActorHello,
    BatchAck,
    BoxSpace,
    HelloReply,
    LearnerStatus,
    TransitionBatch,
)
from steady_shared.zenoh.session import ZenohSettings, open_session

from tests.waiting import wait_until

from .conftest import Child, Processes, endpoint, read_json, wait_exit

KEYS = Keys("test")
OBS = BoxSpace.of(np.array([-1, -1, -8], np.float32), np.array([1, 1, 8], np.float32))  # Pendulum-v1
ACT = BoxSpace.of(np.array([-2], np.float32), np.array([2], np.float32))


def _hello(actor: str, **version3: float) -> bytes:
    """A hello of `actor`; `version3`: incarnation, resend_window and control_hz of a resending actor."""
    return encode(
        ActorHello(
            run_id="test",
            actor_id=actor,
            observation_space=OBS,
            action_space=ACT,
            control_hz=float(version3.get("control_hz", 0.0)),
            exploration="auto",  # whatever the run explores with
            sde_sample_freq=0,
            seed=0,
            incarnation=int(version3.get("incarnation", 0)),
            resend_window=int(version3.get("resend_window", 0)),
        )
    )


def _batch(seq: int, actor: str = "raw", n: int = 8, obs_dim: int = 3) -> TransitionBatch:
    return TransitionBatch(
        run_id="test",
        actor_id=actor,
        seq=seq,
        policy_version=-1,
        observations=np.zeros((n, obs_dim), np.float32),
        actions=np.zeros((n, 1), np.float32),
        rewards=np.ones(n, np.float32),
        next_observations=np.zeros((n, obs_dim), np.float32),
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )


def _ask_hello(session: zenoh.Session, payload: bytes) -> HelloReply:
    for _ in range(300):  # the learner may still be starting
        for reply in session.get(KEYS.hello(), payload=payload, timeout=2.0):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes(), expect=HelloReply)
        time.sleep(0.1)
    raise AssertionError("the learner never answered the hello")


class StatusWatch:
    def __init__(self, session: zenoh.Session) -> None:
        self.latest: LearnerStatus | None = None
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(KEYS.learner_status(), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        status = decode(sample.payload.to_bytes(), expect=LearnerStatus)
        with self.lock:
            self.latest = status

    def counter(self, name: str) -> int:
        with self.lock:
            return self.latest.counters.get(name, 0) if self.latest else 0

    def seq(self) -> int:
        with self.lock:
            return self.latest.seq if self.latest else -1

    def n_updates(self) -> int:
        with self.lock:
            return self.latest.n_updates if self.latest else 0


@pytest.fixture
def peer(processes: Processes) -> Iterator[zenoh.Session]:
    session = open_session(ZenohSettings(connect=(endpoint(processes.port),), listen=("tcp/127.0.0.1:0",)))
    try:
        yield session
    finally:
        session.close()


def test_every_kind_of_bad_input_is_rejected_and_counted(
    processes: Processes, peer: zenoh.Session, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(
        run_dir, "--max-message-bytes", "65536", "-p", "n_timesteps=100000", "--keep-running"
    )
    watch = StatusWatch(peer)

    refused = _ask_hello(peer, b"\x93 not a hello")
    assert not refused.accepted and "hello rejected" in refused.reason
    assert _ask_hello(peer, _hello("raw")).accepted
    wait_until(lambda: watch.seq() >= 0, 60, "learner status")

    publisher = peer.declare_publisher(
        KEYS.transitions("raw"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    ghost = peer.declare_publisher(
        KEYS.transitions("ghost"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    nan = bytearray(encode(_batch(0)))
    where = nan.find(np.ones(8, np.float32).tobytes())
    nan[where : where + 4] = np.float32(np.nan).tobytes()
    wrong_dtype = msgpack.unpackb(encode(_batch(1)), raw=False)
    rewards = wrong_dtype["rewards"]
    rewards.update(dtype="<f8", data=np.ones(8, "<f8").tobytes())
    bad = {
        "dtype": msgpack.packb(wrong_dtype, use_bin_type=True),
        "malformed": b"\xc1garbage",
        "schema_version": msgpack.packb({"v": 1, "type": "transition_batch"}),  # an older schema
        "shape": None,  # wrong observation size for this run: a space mismatch
        "non_finite": bytes(nan),
        "oversized": b"\x00" * 100_000,
    }
    publisher.put(encode(_batch(0)))
    for payload in bad.values():
        # the space mismatch is in sequence: refused for its content, it takes its number (not lost)
        publisher.put(payload if payload is not None else encode(_batch(1, obs_dim=5)))
    ghost.put(encode(_batch(0, actor="ghost")))
    ghost.put(encode(_batch(0, actor="raw")))  # raw's data on another actor's key
    for seq in range(2, 6):
        publisher.put(encode(_batch(seq)))

    expected = {
        "transport/rejected/malformed": 2,  # the garbage hello and the garbage batch
        "transport/rejected/schema_version": 1,
        "transport/rejected/dtype": 1,
        "transport/rejected/space_mismatch": 1,
        "transport/rejected/non_finite": 1,
        "transport/rejected/oversized": 1,
        "transport/rejected/unknown_actor": 1,
        "transport/rejected/key_mismatch": 1,
        "transport/transitions": 5 * 8,
        "transport/rejected_transitions": 8,
    }
    wait_until(lambda: all(watch.counter(k) >= v for k, v in expected.items()), 30, "the counters")
    assert {k: watch.counter(k) for k in expected} == expected
    assert watch.counter("transport/lost") == 0

    # a real actor with other spaces is refused with the learner's reason and exits with code 2
    stranger = processes.actor("stranger", env="MountainCarContinuous-v0")
    assert wait_exit(stranger, 60) == 2
    assert "differ from this run's" in stranger.log_path.read_text()

    # the learner is still running and still accepts valid data
    before = watch.seq()
    publisher.put(encode(_batch(6)))
    wait_until(lambda: watch.counter("transport/transitions") == 48 and watch.seq() > before, 30, "more data")
    assert learner.returncode is None
    learner.interrupt()
    assert wait_exit(learner, 60) == 0
    counters = read_json(run_dir / "summary.json")["counters"]
    assert counters["transport/transitions"] == 48
    assert counters["transport/rejected/space_mismatch"] == 2


def _killer_array() -> dict[str, object]:
    """An empty float32 array whose shape overflows numpy's index type (issue 8, item 1)."""
    return {"dtype": "<f4", "shape": [1, 0, 2147483647], "data": b""}


def _timed_hello(session: zenoh.Session, payload: bytes) -> tuple[HelloReply, float]:
    """Ask with Zenoh's default consolidation and return the reply and the seconds until the query
    finished (the reply is only final once the learner finalises the query)."""
    started = time.monotonic()
    replies = [r for r in session.get(KEYS.hello(), payload=payload, timeout=10.0) if r.ok is not None]
    elapsed = time.monotonic() - started
    assert len(replies) == 1
    sample = replies[0].ok
    assert sample is not None
    return decode(sample.payload.to_bytes(), expect=HelloReply), elapsed


def test_killer_messages_and_forged_sequences_leave_the_learner_ingesting(
    processes: Processes, peer: zenoh.Session, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(run_dir, "-p", "n_timesteps=100000", "--keep-running")
    watch = StatusWatch(peer)
    assert _ask_hello(peer, b"\x93 not a hello").reason  # the learner is up

    # queries are finalised: a default get() ends with the reply, not at its own 10 s timeout
    reply, elapsed = _timed_hello(peer, _hello("raw"))
    assert reply.accepted and elapsed < 2.0, elapsed

    # a hello whose space holds the killer shape is refused with a reply, and counted
    killer_hello = msgpack.unpackb(_hello("k"), raw=False)
    killer_hello["observation_space"]["low"] = _killer_array()
    refused, _ = _timed_hello(peer, msgpack.packb(killer_hello, use_bin_type=True))
    assert not refused.accepted and "hello rejected" in refused.reason
    # unusable action bounds are refused at the hello, not by the model build later
    for low, high, words in (([1.0], [1.0], "low == high"), ([-np.inf], [2.0], "non-finite")):
        odd = replace_action_space(_hello("odd"), low, high)
        refused, _ = _timed_hello(peer, odd)
        assert not refused.accepted and words in refused.reason, refused.reason

    publisher = peer.declare_publisher(
        KEYS.transitions("raw"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    killer_batch = msgpack.unpackb(encode(_batch(0)), raw=False)
    killer_batch["observations"] = _killer_array()
    publisher.put(msgpack.packb(killer_batch, use_bin_type=True))
    # two forged actors at seq 2**63-1 (the old learner's lost counter passed 2**64 and status died),
    # and seq 2**62 under raw's id (which used to turn raw's next batches into "duplicates")
    for forger in ("x", "y"):
        assert _ask_hello(peer, _hello(forger)).accepted
        peer.put(KEYS.transitions(forger), encode(_batch(2**63 - 1, actor=forger)))
    publisher.put(encode(_batch(2**62)))
    for seq in range(3):
        publisher.put(encode(_batch(seq)))

    expected = {
        "transport/transitions": 24,
        "transport/rejected/implausible_seq": 3,
        "transport/rejected/shape": 2,  # the killer hello and the killer batch
        "transport/rejected/invalid_space": 2,
    }
    wait_until(lambda: all(watch.counter(k) >= v for k, v in expected.items()), 30, "the counters")
    assert {k: watch.counter(k) for k in expected} == expected
    assert watch.counter("transport/lost") == 0 and watch.counter("transport/duplicates") == 0
    # the inbox is alive: it still answers a hello and ingests a good batch
    assert _ask_hello(peer, _hello("late")).accepted
    publisher.put(encode(_batch(3)))
    wait_until(lambda: watch.counter("transport/transitions") == 32, 30, "a batch after the killers")
    assert learner.returncode is None
    learner.interrupt()
    assert wait_exit(learner, 60) == 0


def _raw_actor(
    processes: Processes, peer: zenoh.Session, run_dir: Path, *learner_args: str
) -> tuple[Child, StatusWatch, zenoh.Publisher]:
    """A learner that keeps running, its status watched, and the test's peer admitted as actor "raw"
    with a blocking publisher on its transition key."""
    learner = processes.learner(run_dir, "-p", "n_timesteps=100000", "--keep-running", *learner_args)
    watch = StatusWatch(peer)
    assert _ask_hello(peer, _hello("raw")).accepted
    publisher = peer.declare_publisher(
        KEYS.transitions("raw"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    return learner, watch, publisher


def test_a_flood_of_oversized_payloads_is_counted_up_to_zenohs_receive_limit(
    processes: Processes, peer: zenoh.Session, tmp_path: Path
) -> None:
    """Issue 18: of 200 payloads of 8 MiB only about half appeared as `oversized`. Every payload up to
    Zenoh's receive limit (the learner's --max-message-bytes, 1 MiB, plus 64 KiB) reaches the learner
    and is counted; larger ones Zenoh may drop while reassembling, before Steady sees them (documented
    in docs/protocol.md, no counter can see them). Either way the learner ingests on."""
    run_dir = tmp_path / "run"
    learner, watch, publisher = _raw_actor(processes, peer, run_dir)
    just_over = bytes(1024 * 1024 + 48 * 1024)  # over the learner's limit, under Zenoh's
    for _ in range(100):
        publisher.put(just_over)
    wait_until(lambda: watch.counter("transport/rejected/oversized") == 100, 60, "100 counted of 100")
    for _ in range(20):
        publisher.put(bytes(8 * 1024 * 1024))
    time.sleep(2.0)
    assert 100 <= watch.counter("transport/rejected/oversized") <= 120
    publisher.put(encode(_batch(0)))
    wait_until(lambda: watch.counter("transport/transitions") == 8, 30, "a good batch after the flood")
    assert learner.returncode is None
    learner.interrupt()
    assert wait_exit(learner, 60) == 0


def _pendulum_batch(seq: int, *, angular: float = 0.5, reward: float = -3.0) -> bytes:
    """A Pendulum-like batch of 8 transitions: observations inside the space, a usual reward."""
    batch = _batch(seq)
    batch.observations[:] = [0.6, 0.8, angular]
    batch.next_observations[:] = [0.6, 0.8, angular]
    batch.rewards[:] = reward
    return encode(batch)


@pytest.mark.parametrize("bounds", ["on", "off"])
def test_poison_inside_the_absolute_bounds(
    processes: Processes, peer: zenoh.Session, tmp_path: Path, bounds: str
) -> None:
    """Issue 18: observations and rewards of 9.9e5 (inside the absolute bound of 1e6) were trained on
    and the critic's loss reached 2.8e11 with no word. With the run's bounds on (the default) they are
    refused, by kind; with them off (--observation-slack inf --reward-scale-factor inf) the critic's
    loss explodes and the learner counts it (health/critic_loss_explosions, an api event)."""
    off = ["--observation-slack", "inf", "--reward-scale-factor", "inf"] if bounds == "off" else []
    learner, watch, publisher = _raw_actor(processes, peer, tmp_path / "run", *off)
    for seq in range(150):  # 1,200 usual transitions: past the reward scale's warm-up and training
        publisher.put(_pendulum_batch(seq, angular=float(seq % 16) - 8.0))
    wait_until(lambda: watch.counter("transport/transitions") == 1200, 60, "the usual batches")
    wait_until(lambda: watch.n_updates() > 600, 120, "gradient steps on the usual batches")
    seq = 150
    for _ in range(4):
        publisher.put(_pendulum_batch(seq, angular=9.9e5))
        publisher.put(_pendulum_batch(seq + 1, reward=-9.9e5))
        seq += 2
    if bounds == "on":
        wait_until(lambda: watch.counter("transport/rejected/reward_scale") == 4, 30, "the refusals")
        assert watch.counter("transport/rejected/outside_observation_space") == 4
        assert watch.counter("transport/rejected_transitions") == 64
    else:
        for _ in range(30):  # training on after the poison
            publisher.put(_pendulum_batch(seq))
            seq += 1
        wait_until(lambda: watch.counter("health/critic_loss_explosions") >= 1, 120, "the explosion counted")
        assert (
            watch.counter(
                "transport/rejected",
            )
            == 0
        )
    assert learner.returncode is None
    learner.interrupt()
    assert wait_exit(learner, 60) == 0


def test_one_sequence_jump_costs_no_real_data(
    processes: Processes, peer: zenoh.Session, tmp_path: Path
) -> None:
    """Issue 18: a version-3 batch with the actor's real incarnation, seq + 2**30 and oldest_held =
    that seq made the learner count 1,073,741,810 lost and then drop the actor's next 88 real batches
    as duplicates, acknowledging them. Now the jump is refused as implausible and moves nothing: every
    real batch after it is stored and acknowledged in order."""
    run_dir = tmp_path / "run"
    learner = processes.learner(run_dir, "-p", "n_timesteps=100000", "--keep-running")
    watch = StatusWatch(peer)
    acks: list[int] = []
    peer.declare_subscriber(
        KEYS.ack("raw"), lambda s: acks.append(decode(s.payload.to_bytes(), expect=BatchAck).next_seq)
    )
    incarnation = 4242
    assert _ask_hello(peer, _hello("raw", incarnation=incarnation, resend_window=64, control_hz=200)).accepted
    publisher = peer.declare_publisher(
        KEYS.transitions("raw"), congestion_control=zenoh.CongestionControl.BLOCK
    )

    def v3(seq: int, oldest: int | None = None) -> bytes:
        return encode(
            replace(_batch(seq), incarnation=incarnation, oldest_held=seq if oldest is None else oldest)
        )

    for seq in range(3):
        publisher.put(v3(seq, oldest=0))
    jump = 2 + 2**30
    publisher.put(v3(jump))
    for seq in range(3, 91):
        publisher.put(v3(seq, oldest=max(0, seq - 63)))
    wait_until(lambda: watch.counter("transport/transitions") == 91 * 8, 30, "the 91 real batches")
    assert watch.counter("transport/rejected/implausible_seq") == 1
    assert watch.counter("transport/lost") == 0 and watch.counter("transport/duplicates") == 0
    wait_until(lambda: acks and max(acks) == 91, 10, "the acknowledgement of batch 90")
    learner.interrupt()
    assert wait_exit(learner, 60) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["actors"]["raw"]["next_seq"] == 91


def replace_action_space(payload: bytes, low: list[float], high: list[float]) -> bytes:
    wire = msgpack.unpackb(payload, raw=False)
    for name, values in (("low", low), ("high", high)):
        wire["action_space"][name] = {
            "dtype": "<f4",
            "shape": [len(values)],
            "data": np.array(values, np.float32).tobytes(),
        }
    return msgpack.packb(wire, use_bin_type=True)


def test_poison_values_are_refused_and_training_goes_on(
    processes: Processes, peer: zenoh.Session, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    learner, watch, publisher = _raw_actor(processes, peer, run_dir)
    for seq in range(8):  # finite but absurd: these used to make training produce NaN and exit 1
        poison = _batch(seq)
        poison.observations[:] = 3e38
        poison.rewards[:] = 3e38
        publisher.put(encode(poison))
    for seq in range(8, 28):  # 160 good transitions: past learning_starts=100, so it trains
        publisher.put(encode(_batch(seq)))
    wait_until(lambda: watch.counter("transport/transitions") == 160, 30, "the good batches")
    assert watch.counter("transport/rejected/out_of_bounds") == 8
    assert watch.counter("transport/rejected_transitions") == 64
    wait_until(lambda: watch.n_updates() > 0, 60, "gradient steps")
    assert learner.returncode is None
    learner.interrupt()
    assert wait_exit(learner, 60) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 160 and summary["checkpoint"]
