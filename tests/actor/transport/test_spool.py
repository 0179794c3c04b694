"""Holding batches until they are acknowledged: the spool's bounds, the send cursor's rules, the
spooler's numbering, and the spool directory (no network here; see test_delivery.py for Zenoh)."""

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from steady_actor.transport.delivery import Delivery
from steady_actor.transport.outbox import Outbox
from steady_actor.transport.spool import Held, Spool
from steady_actor.transport.spool_dir import SpoolDir, SpoolError
from steady_actor.transport.spooler import Spooler
from steady_shared.protocol.codec import decode
from steady_shared.protocol.messages import BatchAck, HelloReply, TransitionBatch

INCARNATION = 77


def batch(n: int = 2, *, value: float = 0.0) -> TransitionBatch:
    return TransitionBatch(
        run_id="run",
        actor_id="a0",
        seq=0,
        policy_version=-1,
        observations=np.full((n, 3), value, np.float32),
        actions=np.zeros((n, 1), np.float32),
        rewards=np.full(n, value, np.float32),
        next_observations=np.full((n, 3), value, np.float32),
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )


def held(seq: int, size: int = 10, transitions: int = 1) -> Held:
    return Held(seq=seq, transitions=transitions, data=b"x" * size, oldest_held=0)


def fill(spool: Spool, count: int, **kwargs: int) -> None:
    for _ in range(count):
        assert spool.commit(held(spool.next_seq, **kwargs))


def reply(acked_seq: int, incarnation: int = INCARNATION) -> HelloReply:
    return HelloReply(
        run_id="run",
        actor_id="a0",
        accepted=True,
        reason="",
        weights_version=0,
        learning_starts=0,
        use_sde_at_warmup=False,
        sde_sample_freq=-1,
        incarnation=incarnation,
        acked_seq=acked_seq,
    )


def ack(next_seq: int, *, gap: bool = False, incarnation: int = INCARNATION) -> BatchAck:
    return BatchAck(run_id="run", actor_id="a0", incarnation=incarnation, next_seq=next_seq, gap=gap)


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def publish_all(delivery: Delivery) -> list[int]:
    sent = []
    while (ready := delivery.next()) is not None:
        delivery.published(*ready)
        sent.append(ready[0].seq)
    return sent


# -- Spool -----------------------------------------------------------------------------------------
def test_a_full_spool_drops_the_oldest_by_count_and_counts_it() -> None:
    spool = Spool(max_batches=3, max_bytes=10**6)
    fill(spool, 5, transitions=4)
    assert (spool.oldest_held, spool.next_seq, len(spool)) == (2, 5, 3)
    assert (spool.dropped_batches, spool.dropped_transitions) == (2, 8)
    assert (spool.produced_batches, spool.produced_transitions) == (5, 20)
    assert spool.drop_floor == 2  # batches encoded before the drop name an oldest_held that is stale


def test_a_full_spool_drops_the_oldest_by_bytes() -> None:
    spool = Spool(max_batches=100, max_bytes=25)
    fill(spool, 4, size=10)
    assert (spool.oldest_held, len(spool), spool.held_bytes, spool.dropped_batches) == (2, 2, 20, 2)


def test_acknowledged_batches_are_forgotten_and_counted() -> None:
    spool = Spool(max_batches=10, max_bytes=10**6)
    fill(spool, 4, transitions=3)
    assert spool.forget_below(3) == 3
    assert (spool.acked_batches, spool.acked_transitions, spool.oldest_held) == (3, 9, 3)
    assert spool.pending() == (1, 3)
    assert spool.dropped_batches == 0 and spool.drop_floor == 0


def test_a_learner_that_expects_more_moves_the_numbering_on() -> None:
    spool = Spool(max_batches=10, max_bytes=10**6)
    fill(spool, 2)
    spool.forget_below(9)
    assert (spool.next_seq, len(spool)) == (9, 0)
    assert not spool.commit(held(2))  # reserved before the jump: the spooler numbers it again


# -- Delivery --------------------------------------------------------------------------------------
def test_acks_forget_and_an_ack_timeout_rewinds_to_the_oldest_unacked() -> None:
    spool, clock = Spool(10, 10**6), Clock()
    delivery = Delivery(spool, INCARNATION, ack_timeout_s=2.0, clock=clock)
    delivery.on_accepted(reply(0))
    fill(spool, 5)
    assert publish_all(delivery) == [0, 1, 2, 3, 4]
    delivery.on_ack(ack(2))
    assert spool.oldest_held == 2 and spool.acked_batches == 2
    clock.now += 1.9
    assert not delivery.check_timeout()
    clock.now += 0.2  # no progress for 2.1 s since the last ack
    assert delivery.check_timeout() and delivery.ack_timeouts == 1
    assert publish_all(delivery) == [2, 3, 4]
    assert delivery.resent_batches == 3 and delivery.published_batches == 8


def test_timeouts_in_a_row_back_off_and_ack_progress_resets_the_wait() -> None:
    spool, clock = Spool(10, 10**6), Clock()
    delivery = Delivery(spool, INCARNATION, ack_timeout_s=1.0, clock=clock)
    delivery.on_accepted(reply(0))
    fill(spool, 3)
    publish_all(delivery)
    waits = []
    for _ in range(6):
        waited = 0.0
        while not delivery.check_timeout():
            clock.now += 0.25
            waited += 0.25
        waits.append(waited)
        publish_all(delivery)
    assert waits == [1.0, 2.0, 4.0, 8.0, 16.0, 16.0]  # doubling, capped at 16 x the timeout
    assert delivery.timeouts_in_a_row == 6 >= Delivery.REHELLO_AFTER  # the link says hello again
    delivery.on_ack(ack(1))
    assert delivery.timeouts_in_a_row == 0
    clock.now += 1.0
    assert delivery.check_timeout()  # progress: back to the plain timeout
    assert delivery.timeouts_in_a_row == 1
    delivery.on_accepted(reply(1))  # an accepted hello starts the count again
    assert delivery.timeouts_in_a_row == 0


def test_no_timeout_while_new_batches_flow_to_a_slow_learner() -> None:
    spool, clock = Spool(100, 10**6), Clock()
    delivery = Delivery(spool, INCARNATION, ack_timeout_s=2.0, clock=clock)
    delivery.on_accepted(reply(0))
    for _ in range(20):  # 10 s of new batches and no ack: a learner behind its backpressure
        fill(spool, 1)
        publish_all(delivery)
        clock.now += 0.5
        assert not delivery.check_timeout()
    clock.now += 1.6  # then nothing new: 2.1 s since the newest first publish
    assert delivery.check_timeout() and publish_all(delivery) == list(range(20))


def test_nothing_outstanding_never_times_out() -> None:
    spool, clock = Spool(10, 10**6), Clock()
    delivery = Delivery(spool, INCARNATION, clock=clock)
    delivery.on_accepted(reply(0))
    clock.now += 60
    fill(spool, 1)  # held but never published: nothing to time out
    assert not delivery.check_timeout()
    publish_all(delivery)
    clock.now += 1.0  # the timeout counts from the first publish after the idle time
    assert not delivery.check_timeout()


def test_a_gap_rewinds_at_once_but_at_most_once_per_interval() -> None:
    spool, clock = Spool(10, 10**6), Clock()
    delivery = Delivery(spool, INCARNATION, gap_rewind_interval_s=0.5, clock=clock)
    delivery.on_accepted(reply(0))
    fill(spool, 4)
    publish_all(delivery)
    delivery.on_ack(ack(1, gap=True))  # the learner lost 1 and dropped 2 and 3
    assert delivery.gap_rewinds == 1 and publish_all(delivery) == [1, 2, 3]
    delivery.on_ack(ack(1, gap=True))  # a second gap ack for the same burst: not another rewind
    assert delivery.gap_rewinds == 1 and publish_all(delivery) == []
    clock.now += 0.6
    delivery.on_ack(ack(1, gap=True))
    assert delivery.gap_rewinds == 2 and publish_all(delivery) == [1, 2, 3]


def test_a_new_hello_reply_forgets_what_the_learner_has_and_resends_the_rest() -> None:
    spool, clock = Spool(10, 10**6), Clock()
    delivery = Delivery(spool, INCARNATION, clock=clock)
    delivery.on_accepted(reply(0))
    fill(spool, 6)
    publish_all(delivery)
    delivery.on_accepted(reply(4))  # a restarted learner recovered 0..3 from its write-ahead log
    assert spool.oldest_held == 4 and spool.acked_batches == 4
    assert publish_all(delivery) == [4, 5]


def test_acks_for_unpublished_numbers_or_another_incarnation_are_ignored() -> None:
    spool = Spool(10, 10**6)
    delivery = Delivery(spool, INCARNATION, clock=Clock())
    delivery.on_accepted(reply(0))
    fill(spool, 3)
    delivery.published(*delivery.next())  # type: ignore[misc]
    delivery.on_ack(ack(3))  # 1 and 2 were never published: a forged or confused ack
    delivery.on_ack(ack(1, incarnation=INCARNATION + 1))
    assert delivery.ignored_acks == 2 and len(spool) == 3
    delivery.on_ack(ack(1))
    assert len(spool) == 2


def test_an_ack_that_overtakes_the_put_counts() -> None:
    """The learner's ack can arrive (another thread) while the put of its batch has not returned:
    it must forget the batch, not be ignored (the run's last batch would wait out the ack timeout
    and go twice); and a number that is not being put stays refused."""
    spool, clock = Spool(10, 10**6), Clock()
    delivery = Delivery(spool, INCARNATION, clock=clock)
    delivery.on_accepted(reply(0))
    fill(spool, 2)
    held, generation = delivery.next()  # type: ignore[misc]
    delivery.publishing(held)
    delivery.on_ack(ack(2))  # 1 is not being put: forged or confused
    delivery.on_ack(ack(1))  # the put of 0 has not returned yet
    delivery.published(held, generation)
    assert delivery.ignored_acks == 1 and spool.oldest_held == 1 and len(spool) == 1
    assert delivery.resent_batches == 0 and publish_all(delivery) == [1]
    clock.now += 10 * delivery.ack_timeout_s
    delivery.on_ack(ack(2))
    assert delivery.done() and not delivery.check_timeout()


def test_a_version_2_learner_gets_each_batch_once_and_nothing_is_held() -> None:
    spool = Spool(10, 10**6)
    delivery = Delivery(spool, INCARNATION, clock=Clock())
    delivery.on_accepted(reply(0, incarnation=0))  # a version-2 reply echoes no incarnation
    assert not delivery.acks
    fill(spool, 3)
    assert publish_all(delivery) == [0, 1, 2]
    assert len(spool) == 0 and spool.acked_batches == 0 and spool.released_batches == 3
    assert not delivery.check_timeout() and delivery.resent_batches == 0


# -- Spooler ---------------------------------------------------------------------------------------
def test_an_unencodable_batch_is_dropped_before_it_gets_a_number() -> None:
    inbox, spool = Outbox(10), Spool(10, 10**6)
    spooler = Spooler(inbox, spool, lambda: INCARNATION, max_message_bytes=1 << 20)
    for item in (batch(), batch(3, value=float("nan")), batch(), batch(2, value=float("inf"))):
        inbox.put(item)
    spooler.drain()
    assert (spooler.unsendable_batches, spooler.unsendable_transitions) == (2, 5)
    assert len(inbox) == 0  # never retried
    decoded = [decode(spool.first_from(s).data, expect=TransitionBatch) for s in (0, 1)]  # type: ignore[union-attr]
    assert [b.seq for b in decoded] == [0, 1] and spool.next_seq == 2  # no hole
    assert all(b.incarnation == INCARNATION and b.oldest_held == 0 for b in decoded)


def test_against_a_version_2_learner_batches_are_written_as_version_2() -> None:
    inbox, spool = Outbox(10), Spool(10, 10**6)
    spooler = Spooler(inbox, spool, lambda: 0, max_message_bytes=1 << 20)
    inbox.put(batch())
    spooler.drain()
    decoded = decode(spool.first_from(0).data, expect=TransitionBatch)  # type: ignore[union-attr]
    assert (decoded.incarnation, decoded.oldest_held) == (0, -1)


# -- SpoolDir --------------------------------------------------------------------------------------
def test_the_spool_directory_keeps_the_incarnation_and_the_batches(tmp_path: Path) -> None:
    first = SpoolDir(tmp_path, "run", "a0")
    assert 1 <= first.incarnation < 2**63
    for seq in range(4):
        first.write(seq, bytes([seq]))
    first.delete_below(2)
    first.save_watermark(2)
    (tmp_path / "00000000000000000009.batch.tmp").write_bytes(b"torn")
    again = SpoolDir(tmp_path, "run", "a0")
    assert again.incarnation == first.incarnation and again.watermark == 2
    assert again.load() == [(2, b"\x02"), (3, b"\x03")]
    assert not list(tmp_path.glob("*.tmp"))
    assert SpoolDir(tmp_path / "other", "run", "a0").incarnation != first.incarnation


def test_a_spool_directory_of_another_actor_is_refused(tmp_path: Path) -> None:
    SpoolDir(tmp_path, "run", "a0")
    with pytest.raises(SpoolError, match="belongs to run 'run' actor 'a0'"):
        SpoolDir(tmp_path, "run", "a1")
    (tmp_path / "meta.json").write_text("{not json")
    with pytest.raises(SpoolError, match="unreadable"):
        SpoolDir(tmp_path, "run", "a0")


def test_a_spooler_with_a_directory_writes_held_batches_and_deletes_forgotten_ones(tmp_path: Path) -> None:
    inbox, spool = Outbox(10), Spool(10, 10**6)
    directory = SpoolDir(tmp_path, "run", "a0")
    spooler = Spooler(inbox, spool, lambda: INCARNATION, directory=directory, max_message_bytes=1 << 20)
    for _ in range(3):
        inbox.put(batch())
    spooler.drain()
    assert sorted(p.name for p in tmp_path.glob("*.batch")) == [f"{s:020d}.batch" for s in range(3)]
    assert (tmp_path / "00000000000000000001.batch").read_bytes() == spool.first_from(1).data  # type: ignore[union-attr]
    spool.forget_below(2)
    spooler.stop()
    assert [p.name for p in tmp_path.glob("*.batch")] == [f"{2:020d}.batch"]
    assert SpoolDir(tmp_path, "run", "a0").watermark == 2


@contextmanager
def offline_link(queue_capacity: int, spool_dir: Path | None) -> Iterator[Any]:
    """An ActorLink of actor a0 (Pendulum-sized spaces) on a Zenoh session with no learner."""
    from steady_actor.transport.link import ActorLink
    from steady_shared.protocol.messages import ActorHello, BoxSpace
    from steady_shared.zenoh.session import ZenohSettings, open_session

    hello = ActorHello(
        run_id="run",
        actor_id="a0",
        observation_space=BoxSpace.of([-1.0] * 3, [1.0] * 3),
        action_space=BoxSpace.of([-2.0], [2.0]),
        control_hz=0.0,
        exploration="auto",
        sde_sample_freq=0,
        seed=0,
    )
    session = open_session(ZenohSettings(listen=("tcp/127.0.0.1:0",)))
    try:
        yield ActorLink(
            session,
            hello,
            queue_capacity=queue_capacity,
            action_low=np.array([-2.0], np.float32),
            action_high=np.array([2.0], np.float32),
            spool_dir=spool_dir,
        )
    finally:
        session.close()


def test_a_restart_holds_the_consecutive_spooled_batches_and_counts_the_rest(tmp_path: Path) -> None:
    from steady_actor.transport.spooler import encode_held

    directory = SpoolDir(tmp_path, "run", "a0")
    for seq in (0, 1, 3, 4):  # 2 never reached the disk (it was full), and 1 is corrupt
        directory.write(seq, encode_held(batch(5), seq, directory.incarnation, 0, 1 << 20).data)
    (tmp_path / f"{1:020d}.batch").write_bytes(b"\x81\xa1v\x03")
    with offline_link(10, tmp_path) as link:
        stats = link.stats()
        link.close(flush_timeout_s=0)
    assert link.hello.incarnation == directory.incarnation
    # held batches must be consecutive: 3 and 4 are held; 0, the corrupt 1 and the missing 2 are
    # given up and counted (the learner counts them lost: batch 3 will carry oldest_held 3)
    assert (stats["restored_batches"], stats["restored_transitions"]) == (2, 10)
    assert (stats["dropped_batches"], stats["dropped_transitions"]) == (3, 5)
    assert link.spool.drop_floor == 3
    assert link.spool.next_seq == 5


@pytest.mark.parametrize("spooled", [True, False])
def test_a_stopping_actor_says_what_was_not_delivered_and_where(tmp_path: Path, spooled: bool) -> None:
    """Issue 18 item 5: actors stopped during a network cut exited with 205 transitions pending and,
    without a spool folder, said nothing of them. The exit report names the count and where they are."""
    with offline_link(2, tmp_path if spooled else None) as link:
        assert link.exit_report() is None
        for _ in range(3):  # no learner: nothing is acknowledged, and the third drops the first
            link.send(batch(5))
        link.close(flush_timeout_s=0)
    report = link.exit_report()
    assert report is not None and "10 transitions (2 batches) were not acknowledged" in report
    assert (f"kept in {tmp_path}" in report) if spooled else ("LOST" in report and "--spool-dir" in report)
    assert "5 transitions (1 batches) were dropped unsent" in report
