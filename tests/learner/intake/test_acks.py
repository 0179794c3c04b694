"""Acks are coalesced per actor, urgent ones go out at once, the newest position wins."""

from steady_learner.intake.acks import AckCoalescer
from steady_learner.intake.ingest import Ack


def test_acks_are_coalesced_per_actor_and_urgent_ones_are_not_held() -> None:
    sent: list[Ack] = []
    acks = AckCoalescer(sent.append, interval_s=0.02)
    acks.note(Ack("a", 1, 1))
    acks.note(Ack("a", 1, 2))
    acks.note(Ack("b", 5, 9))
    assert acks.flush(0.0) == 2
    assert [(a.actor_id, a.next_seq) for a in sent] == [("a", 2), ("b", 9)]
    acks.note(Ack("a", 1, 3))
    assert acks.flush(0.01) == 0  # too soon for a routine ack
    acks.note(Ack("b", 5, 9, gap=True, urgent=True))
    assert acks.flush(0.011) == 1 and sent[-1].gap
    assert acks.flush(0.03) == 1 and sent[-1].next_seq == 3
    assert acks.pending == 0


def test_a_new_incarnation_replaces_the_pending_ack() -> None:
    sent: list[Ack] = []
    acks = AckCoalescer(sent.append)
    acks.note(Ack("a", 1, 50))
    acks.note(Ack("a", 2, 1))
    acks.flush(0.0)
    assert [(a.incarnation, a.next_seq) for a in sent] == [(2, 1)]
