"""The inbox thread's bounds and duties, with fake Zenoh channels and queries: the query queue is
bounded, every query is finalised, a full hand-over queue still lets hellos through, acks follow the
write-ahead log, and an unexpected error in one message is counted while the loop goes on."""

import queue
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from steady_learner.intake.inbox import Handed, Inbox
from steady_learner.intake.ingest import Admission, Ingest
from steady_learner.intake.wal import WriteAheadLog
from steady_learner.settings import LearnerSettings
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import (
    ActorHello,
    BatchAck,
    BoxSpace,
    EpisodeReport,
    HelloReply,
    TransitionBatch,
)
from steady_shared.zenoh.session import ZenohSettings

OBS = BoxSpace.of(np.full(3, -np.inf), np.full(3, np.inf))
ACT = BoxSpace.of(np.full(1, -2.0), np.full(1, 2.0))
KEYS = Keys("run")


class FakePayload:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class FakeQuery:
    def __init__(self, payload: bytes, key: str = KEYS.hello()) -> None:
        self.key_expr = key
        self.payload = FakePayload(payload)
        self.replies: list[bytes] = []
        self.errors: list[bytes] = []
        self.dropped = False

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append(payload)

    def reply_err(self, payload: bytes) -> None:
        self.errors.append(payload)

    def drop(self) -> None:
        self.dropped = True


class FakeSample:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key
        self.payload = FakePayload(payload)


class FakeChannel:
    def __init__(self, items: list[Any] | None = None) -> None:
        self.items = list(items or [])

    def try_recv(self) -> Any:
        return self.items.pop(0) if self.items else None


def hello(actor: str = "a0", incarnation: int = 3) -> bytes:
    return encode(
        ActorHello(
            run_id="run",
            actor_id=actor,
            observation_space=OBS,
            action_space=ACT,
            control_hz=0.0,
            exploration="gsde",
            sde_sample_freq=0,
            seed=1,
            incarnation=incarnation,
            resend_window=100,
        )
    )


def batch(seq: int) -> bytes:
    n = 2
    return encode(
        TransitionBatch(
            run_id="run",
            actor_id="a0",
            seq=seq,
            policy_version=-1,
            observations=np.zeros((n, 3), np.float32),
            actions=np.zeros((n, 1), np.float32),
            rewards=np.zeros(n, np.float32),
            next_observations=np.zeros((n, 3), np.float32),
            terminated=np.zeros(n, bool),
            truncated=np.zeros(n, bool),
            incarnation=3,
            oldest_held=0,
        )
    )


def reply_for(admission: Admission) -> HelloReply:
    hello = admission.hello
    return HelloReply(
        run_id="run",
        actor_id=hello.actor_id if hello else "unknown",
        accepted=not admission.reason,
        reason=admission.reason,
        weights_version=-1,
        learning_starts=0,
        use_sde_at_warmup=False,
        sde_sample_freq=0,
        incarnation=hello.incarnation if hello else 0,
        acked_seq=admission.acked_seq,
    )


def make(
    tmp_path: Path, *, queue_size: int = 4, max_queries: int = 4
) -> tuple[Inbox, queue.Queue[Handed], list[tuple[str, bytes]], WriteAheadLog, threading.Event]:
    wal = WriteAheadLog(tmp_path / "wal")
    ingest = Ingest("run", max_message_bytes=1 << 20, journal=wal)
    accepted: queue.Queue[Handed] = queue.Queue(maxsize=queue_size)
    reports: queue.Queue[EpisodeReport] = queue.Queue(maxsize=4)
    sent: list[tuple[str, bytes]] = []
    stop = threading.Event()
    inbox = Inbox(
        ingest=ingest,
        wal=wal,
        keys=KEYS,
        hello_reply=reply_for,
        latest_weights=lambda: None,
        put_ack=lambda key, payload: sent.append((key, payload)),
        on_command=lambda payload: None,
        accepted=accepted,
        reports=reports,
        max_pending_queries=max_queries,
        stop=stop,
        ack_interval_s=0.0,
    )
    return inbox, accepted, sent, wal, stop


def test_the_query_queue_is_bounded_and_every_query_is_finalised(tmp_path: Path) -> None:
    inbox, _, _, _, _ = make(tmp_path, max_queries=2)
    enqueue = inbox.query_handler("hello")
    queries = [FakeQuery(hello(f"a{i}")) for i in range(3)]
    for query in queries:
        enqueue(query)
    assert queries[2].errors and queries[2].dropped  # refused at once, not left waiting
    assert inbox.ingest.counter_values()["learner/queries_refused"] == 1
    assert inbox.answer_queries()
    for query in queries[:2]:
        assert query.dropped and decode(query.replies[0], expect=HelloReply).accepted
    weights = FakeQuery(b"")
    inbox.query_handler("weights")(weights)
    inbox.answer_queries()
    assert weights.errors == [b"no weights published yet"] and weights.dropped


def test_batches_are_in_the_log_before_they_are_acked(tmp_path: Path) -> None:
    inbox, accepted, sent, wal, stop = make(tmp_path)
    inbox.query_handler("hello")(FakeQuery(hello()))
    inbox.answer_queries()
    transitions = FakeChannel([FakeSample(KEYS.transitions("a0"), batch(s)) for s in range(3)])

    def stop_when_drained() -> None:
        while transitions.items or accepted.qsize() < 3:
            time.sleep(0.001)
        time.sleep(0.05)
        stop.set()

    threading.Thread(target=stop_when_drained).start()
    inbox.run(transitions, FakeChannel(), FakeChannel())
    assert accepted.qsize() == 3
    acks = [decode(payload, expect=BatchAck) for key, payload in sent]
    assert acks and acks[-1].next_seq == 3 and acks[-1].incarnation == 3
    on_disk = [kind for _, kind, _ in WriteAheadLog(tmp_path / "wal").records()]
    assert on_disk == [1, 2, 2, 2]  # the spaces' hello, then the three batches
    wal.close()


def test_a_full_hand_over_queue_blocks_ingest_but_not_hellos(tmp_path: Path) -> None:
    inbox, accepted, _, wal, stop = make(tmp_path, queue_size=1)
    inbox.query_handler("hello")(FakeQuery(hello()))
    inbox.answer_queries()
    transitions = FakeChannel([FakeSample(KEYS.transitions("a0"), batch(s)) for s in range(5)])
    thread = threading.Thread(target=inbox.run, args=(transitions, FakeChannel(), FakeChannel()))
    thread.start()
    try:
        deadline = time.monotonic() + 5
        while not accepted.full() and time.monotonic() < deadline:
            time.sleep(0.01)
        late = FakeQuery(hello("a1"))
        inbox.query_handler("hello")(late)
        while not late.dropped and time.monotonic() < deadline:
            time.sleep(0.01)
        assert late.dropped and decode(late.replies[0], expect=HelloReply).accepted
        assert accepted.qsize() == 1  # the rest waits: nothing more is handed over
    finally:
        stop.set()
        thread.join(timeout=5)
    wal.close()


def test_an_unexpected_error_in_one_message_is_counted_and_the_loop_goes_on(tmp_path: Path) -> None:
    inbox, accepted, _, wal, stop = make(tmp_path)
    inbox.query_handler("hello")(FakeQuery(hello()))
    inbox.answer_queries()

    class Exploding:
        key_expr = KEYS.transitions("a0")

        @property
        def payload(self) -> FakePayload:
            raise RuntimeError("boom")

    transitions = FakeChannel([Exploding(), FakeSample(KEYS.transitions("a0"), batch(0))])

    def stop_soon() -> None:
        deadline = time.monotonic() + 5
        while accepted.empty() and time.monotonic() < deadline:
            time.sleep(0.001)
        stop.set()

    threading.Thread(target=stop_soon).start()
    inbox.run(transitions, FakeChannel(), FakeChannel())
    assert accepted.qsize() == 1
    assert inbox.ingest.counter_values()["learner/internal_errors"] == 1
    wal.close()


def test_channel_capacity_is_bounded_in_bytes_and_zenoh_gets_the_message_limit(tmp_path: Path) -> None:
    settings = LearnerSettings(run_id="run", run_dir=tmp_path, zenoh=ZenohSettings())
    assert settings.max_message_bytes == 1 << 20 and settings.channel_capacity == 64
    big = LearnerSettings(run_id="run", run_dir=tmp_path, zenoh=ZenohSettings(), max_message_bytes=8 << 20)
    assert big.channel_capacity * big.max_message_bytes <= 128 << 20
    config = ZenohSettings(max_message_bytes=123_456).to_config()
    assert config.get_json("transport/link/rx/max_message_size") == "123456"


def spilling(
    tmp_path: Path, batches: int
) -> tuple[Inbox, queue.Queue[Handed], WriteAheadLog, threading.Event, FakeChannel]:
    """An inbox with a hand-over queue of one batch and a spill, a0 admitted, `batches` waiting."""
    from steady_learner.intake.spill import Spill

    inbox, accepted, _, wal, stop = make(tmp_path, queue_size=1)
    inbox.spill = Spill(wal, max_batches=100)
    inbox.query_handler("hello")(FakeQuery(hello()))
    inbox.answer_queries()
    return inbox, accepted, wal, stop, FakeChannel([transition(s) for s in range(batches)])


def transition(seq: int) -> FakeSample:
    return FakeSample(KEYS.transitions("a0"), batch(seq))


def test_a_full_hand_over_queue_spills_into_the_log_without_blocking(tmp_path: Path) -> None:
    inbox, accepted, wal, stop, transitions = spilling(tmp_path, 5)

    def stop_when_read() -> None:
        deadline = time.monotonic() + 5
        while transitions.items and time.monotonic() < deadline:
            time.sleep(0.001)
        time.sleep(0.05)
        stop.set()

    threading.Thread(target=stop_when_read).start()
    inbox.run(transitions, FakeChannel(), FakeChannel())
    assert not transitions.items and accepted.qsize() == 1  # nothing waited for the main thread
    spill = inbox.spill
    assert spill.active and spill.total == 4
    drained = accepted.get_nowait()[1]
    seqs = []
    while (record := spill.next_record(drained)) is not None:
        position, kind, body = record
        spill.consumed(position, batch=kind == 2)
        drained = position
        seqs.append(decode(body, expect=TransitionBatch).seq)
    assert seqs == [1, 2, 3, 4] and not spill.active
    wal.close()


def test_a_hello_on_an_actors_own_key_must_come_from_that_actor(tmp_path: Path) -> None:
    """A login that may ask only its own hello key (the secured router's rule) cannot speak for another
    actor: the learner refuses a hello whose actor id is not the key's, and anything under the hello
    key that is no actor's key."""
    inbox, _, _, _, _ = make(tmp_path)
    own = FakeQuery(hello("a0"), KEYS.hello_from("a0"))
    forged = FakeQuery(hello("a1", incarnation=9), KEYS.hello_from("a0"))
    deeper = FakeQuery(hello("a0"), KEYS.hello_from("a0") + "/x")
    for query in (own, forged, deeper):
        inbox.query_handler("hello")(query)
    inbox.answer_queries()
    assert decode(own.replies[0], expect=HelloReply).accepted
    refused = decode(forged.replies[0], expect=HelloReply)
    assert not refused.accepted and "asked on 'a0'" in refused.reason
    assert deeper.replies == [] and deeper.errors and deeper.dropped
    assert "a1" not in inbox.ingest.sequences  # the forged incarnation moved nothing
    assert inbox.ingest.counter_values()["transport/rejected/key_mismatch"] == 2


def test_the_inbox_takes_no_batch_while_the_main_thread_reads_a_spill_back(tmp_path: Path) -> None:
    inbox, accepted, wal, stop, transitions = spilling(tmp_path, 3)
    spill = inbox.spill
    assert spill is not None
    inbox._pass(transitions, FakeChannel(), FakeChannel())  # 0 queued, 1 and 2 spilled (main stalled)
    assert accepted.qsize() == 1 and spill.total == 2 and not transitions.items
    transitions.items.extend(transition(s) for s in range(3, 6))
    drained = accepted.get_nowait()[1]  # the main thread is back: the queue is empty, the spill open
    inbox._pass(transitions, FakeChannel(), FakeChannel())
    assert len(transitions.items) == 3 and accepted.empty()  # left with Zenoh: nothing taken
    while (record := spill.next_record(drained)) is not None:
        drained = record[0]
        spill.consumed(drained, batch=True)
    assert not spill.active
    inbox._pass(transitions, FakeChannel(), FakeChannel())  # read back: the inbox takes again
    assert len(transitions.items) < 3
    assert inbox.ingest.counters["learner/spilled_batches"] >= 2
    stop.set()
    wal.close()


def test_the_inbox_polls_fast_while_messages_come_and_slowly_once_quiet(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """0.5 ms sleeps while a message came within 50 ms, 5 ms sleeps after (an idle learner wakes 200
    times a second, not 2,000); the first message after a quiet spell brings the fast polls back."""
    import steady_learner.intake.inbox as inbox_module

    inbox, accepted, _, wal, stop = make(tmp_path, queue_size=16)
    clock = [1000.0]
    sleeps: list[float] = []
    transitions = FakeChannel()

    def fake_sleep(seconds: float) -> None:
        sleeps.append(seconds)
        clock[0] += seconds
        if len(sleeps) == 130:  # a batch arrives in the quiet spell
            transitions.items.append(FakeSample(KEYS.transitions("a0"), batch(0)))
        if len(sleeps) >= 150:
            stop.set()

    monkeypatch.setattr(inbox_module.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(inbox_module.time, "sleep", fake_sleep)
    inbox.query_handler("hello")(FakeQuery(hello()))
    inbox.run(transitions, FakeChannel(), FakeChannel())  # the hello makes the first pass busy

    fast, quiet = inbox_module.POLL_S, inbox_module.QUIET_POLL_S
    n_fast = round(inbox_module.QUIET_AFTER_S / fast)  # 100: 50 ms of fast polls after the message
    assert sleeps[:n_fast] == [fast] * n_fast
    assert set(sleeps[n_fast + 1 : 130]) == {quiet}  # (+ 1: the float sum of the sleeps may round)
    assert sleeps[130:150] == [fast] * 20  # the batch in the quiet spell brought them back
    assert accepted.qsize() == 1
    wal.close()
