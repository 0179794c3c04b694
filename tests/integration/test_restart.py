"""A killed learner restarts from its checkpoint and write-ahead log; its actor keeps acting, waits,
resends what was not acknowledged, and carries on."""

import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import zenoh
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.messages import ActorHello, BatchAck, TransitionBatch
from steady_shared.zenoh.session import ZenohSettings, open_session

from tests.waiting import wait_until

from .conftest import Processes, endpoint, read_json, wait_exit
from .test_bad_input import KEYS, StatusWatch, _ask_hello, _batch, _hello


def test_killed_learner_resumes_from_its_checkpoint(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    args = ["-p", "n_timesteps=2000", "--checkpoint-every-steps", "200", "--publish-every-updates", "32"]
    first = processes.learner(run_dir, *args, name="learner-1")
    actor = processes.actor("a0", "--control-hz", "100", "--swap-at", "immediate")
    state_file = run_dir / "checkpoint" / "state.json"

    def checkpointed() -> bool:
        return state_file.exists() and read_json(state_file)["num_timesteps"] >= 300

    wait_until(checkpointed, 60, "a checkpoint")
    time.sleep(1.0)  # publish a few versions after the checkpoint: the new learner must not reuse them
    first.process.send_signal(signal.SIGKILL)
    first.process.wait(timeout=10)
    at_kill = read_json(state_file)
    published_before_kill = int((run_dir / "checkpoint" / "published_version").read_text())
    assert published_before_kill > at_kill["weights_version"]

    second = processes.learner(run_dir, *args, name="learner-2")
    assert wait_exit(second, 120) == 0
    assert wait_exit(actor, 60) == 0

    log = second.log_path.read_text()
    assert f"resumed run test at {at_kill['num_timesteps']} steps" in log
    assert f"weights version {published_before_kill}" in log
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 2000
    assert summary["weights_version"] > published_before_kill
    sent = read_json(tmp_path / "a0.json")
    # every batch is stored once: the checkpoint, the write-ahead log after it and the actor's resends
    # of what was not acknowledged make it whole
    assert summary["actors"]["a0"]["next_seq"] == sent["sent_batches"]
    assert summary["counters"].get("transport/lost", 0) == 0
    assert sent["acked_transitions"] == sent["sent_transitions"] and sent["dropped_transitions"] == 0
    assert summary["counters"]["transport/transitions"] == sent["sent_transitions"]
    assert "replayed" in log
    versions = sent["weights_versions_installed"]
    assert versions == sorted(set(versions))
    assert any(v > published_before_kill for v in versions)  # it took weights from the new learner


def test_learner_killed_before_its_first_checkpoint_loses_nothing(
    processes: Processes, tmp_path: Path
) -> None:
    """No checkpoint yet: the restarted learner rebuilds its buffer from the write-ahead log, continues
    the weights versions above the last one published (item 12), and the actor resends only what was
    never acknowledged, so every transition it produced is stored exactly once."""
    run_dir = tmp_path / "run"
    args = ["-p", "n_timesteps=1500", "--checkpoint-every-steps", "100000", "--publish-every-updates", "32"]
    first = processes.learner(run_dir, *args, name="learner-1")
    spool = tmp_path / "spool"
    actor = processes.actor("a0", "--control-hz", "100", "--swap-at", "immediate", "--spool-dir", str(spool))
    published = run_dir / "checkpoint" / "published_version"

    def versions_out() -> bool:
        return published.exists() and int(published.read_text() or -1) >= 2

    wait_until(versions_out, 90, "a few published weights versions")
    first.process.send_signal(signal.SIGKILL)
    first.process.wait(timeout=10)
    assert not (run_dir / "checkpoint" / "state.json").exists()
    published_before_kill = int(published.read_text())
    time.sleep(1.0)  # the actor keeps acting and holds what it cannot deliver

    second = processes.learner(run_dir, *args, name="learner-2")
    assert wait_exit(second, 120) == 0
    assert wait_exit(actor, 60) == 0
    log = second.log_path.read_text()
    assert "replayed" in log and "write-ahead log records" in log
    summary = read_json(run_dir / "summary.json")
    sent = read_json(tmp_path / "a0.json")
    assert summary["num_timesteps"] == 1500
    assert summary["weights_version"] > published_before_kill
    assert any(v > published_before_kill for v in sent["weights_versions_installed"])
    counters = summary["counters"]
    assert counters.get("transport/lost", 0) == 0
    assert sent["dropped_transitions"] == 0 and sent["pending_transitions"] == 0
    assert sent["acked_transitions"] == sent["sent_transitions"]
    assert counters["transport/transitions"] == sent["sent_transitions"]
    assert summary["actors"]["a0"]["next_seq"] == sent["sent_batches"]


def test_a_scripted_v3_peer_learns_what_survived_a_kill(processes: Processes, tmp_path: Path) -> None:
    """The learner acknowledges batches once they are in its write-ahead log; killed with -9 before any
    checkpoint and restarted, it replays them and tells the same incarnation where to resume."""
    run_dir = tmp_path / "run"
    args = ["-p", "n_timesteps=100000", "--keep-running", "--checkpoint-every-steps", "100000"]
    first = processes.learner(run_dir, *args, name="learner-1")
    session = open_session(ZenohSettings(connect=(endpoint(processes.port),), listen=("tcp/127.0.0.1:0",)))
    try:
        acks: list[BatchAck] = []
        lock = threading.Lock()

        def on_ack(sample: zenoh.Sample) -> None:
            with lock:
                acks.append(decode(sample.payload.to_bytes(), expect=BatchAck))

        subscriber = session.declare_subscriber(KEYS.ack("v3"), on_ack)
        hello = _v3_hello()
        reply = _ask_hello(session, hello)
        assert reply.accepted and (reply.incarnation, reply.acked_seq) == (INCARNATION, 0)
        publisher = session.declare_publisher(
            KEYS.transitions("v3"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        for seq in range(10):
            publisher.put(encode(_v3_batch(seq)))

        def acked(upto: int) -> bool:
            with lock:
                return any(a.next_seq == upto and a.incarnation == INCARNATION for a in acks)

        wait_until(lambda: acked(10), 30, "an ack of all ten batches")
        first.process.send_signal(signal.SIGKILL)
        first.process.wait(timeout=10)

        processes.learner(run_dir, *args, name="learner-2")
        watch = StatusWatch(session)
        reply = _ask_hello(session, hello)
        assert reply.accepted and (reply.incarnation, reply.acked_seq) == (INCARNATION, 10)
        wait_until(lambda: watch.counter("transport/transitions") == 80, 30, "the replayed transitions")
        publisher.put(encode(_v3_batch(9)))  # a resend of an acknowledged batch: a duplicate, re-acked
        publisher.put(encode(_v3_batch(10)))
        wait_until(lambda: watch.counter("transport/transitions") == 88, 30, "the next batch")
        wait_until(lambda: acked(11), 30, "the ack after the restart")
        assert watch.counter("transport/duplicates") == 1 and watch.counter("transport/lost") == 0
        subscriber.undeclare()
    finally:
        session.close()


INCARNATION = 123_456_789


def _v3_hello() -> bytes:
    wire = decode(_hello("v3"), expect=ActorHello)
    return encode(replace(wire, incarnation=INCARNATION, resend_window=100))


def _v3_batch(seq: int) -> TransitionBatch:
    return replace(_batch(seq, actor="v3"), incarnation=INCARNATION, oldest_held=0)
