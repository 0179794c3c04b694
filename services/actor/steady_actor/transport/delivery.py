"""Which held batch the sender publishes next: go-back-N over the spool, driven by the learner's acks.

Against a version-3 learner (its hello reply echoes this actor's incarnation):
  - the sender publishes held batches in seq order from `next_to_send`;
  - a `BatchAck` forgets every batch below its `next_seq` (those are durable at the learner); one with
    `gap=True` rewinds to `next_seq` at once (at most once per `gap_rewind_interval_s`);
  - when published batches are unacknowledged and for `ack_timeout_s` no ack has made progress and no
    new batch was published, the sender rewinds to the oldest held batch (the last batches were lost,
    a cut ended while nothing new was sent); each timeout in a row doubles the wait (up to
    `MAX_BACKOFF` times `ack_timeout_s`), so a learner that is only slow is not flooded with resends;
    ack progress resets it; after `REHELLO_AFTER` timeouts in a row (`timeouts_in_a_row`) the link
    says hello again: a learner that restarted while its liveliness token seemed to stay (another
    session holding one of that name) no longer knows this actor and never acknowledges it;
  - an accepted hello reply forgets everything below its `acked_seq` and resends from there.
Against a version-2 learner (reply incarnation 0) there are no acks: each batch is forgotten as soon
as it is published and nothing is resent (what a cut loses the learner counts as lost).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from steady_shared.protocol.messages import BatchAck, HelloReply

from steady_actor.transport.spool import Held, Spool


class Delivery:
    """The send cursor over a `Spool` and the rules that move it (thread-safe)."""

    MAX_BACKOFF = 16
    REHELLO_AFTER = 3
    """Ack timeouts in a row (2 + 4 + 8 s with the default timeout) after which the link says hello
    again."""

    def __init__(
        self,
        spool: Spool,
        incarnation: int,
        *,
        ack_timeout_s: float = 2.0,
        gap_rewind_interval_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if ack_timeout_s <= 0:
            raise ValueError(f"ack timeout must be > 0 s, got {ack_timeout_s}")
        self.spool, self.incarnation = spool, incarnation
        self.ack_timeout_s, self.gap_rewind_interval_s = ack_timeout_s, gap_rewind_interval_s
        self._clock = clock
        self._lock = threading.Lock()
        self.acks = False
        """True once a version-3 learner accepted this incarnation: batches wait for acks."""
        self.next_to_send = 0
        self._generation = 0
        self._high_water = -1
        """The highest seq ever published (a publish at or below it is a resend)."""
        self._publishing = -1
        """The seq being put now (`publishing`): its ack may come back before `published` is called."""
        self._last_progress = 0.0
        self._timeout_s = ack_timeout_s
        self._last_gap_rewind = -1e9
        self.published_batches = 0
        self.resent_batches = 0
        self.ack_timeouts = 0
        self.timeouts_in_a_row = 0
        """Ack timeouts since the last ack progress or accepted hello."""
        self.gap_rewinds = 0
        self.ignored_acks = 0
        """Acks of another incarnation, or for numbers this actor never published."""

    # -- events ----------------------------------------------------------------------------------
    def on_accepted(self, reply: HelloReply) -> None:
        """A learner accepted the hello: forget what it has and resend from its `acked_seq`."""
        with self._lock:
            self.acks = self.incarnation > 0 and reply.incarnation == self.incarnation
            if self.acks:
                self.spool.forget_below(reply.acked_seq)
                self.next_to_send = reply.acked_seq
                self._high_water = max(self._high_water, reply.acked_seq - 1)
            else:
                self.next_to_send = self.spool.oldest_held
            self._generation += 1
            self._last_progress = self._clock()
            self._timeout_s = self.ack_timeout_s
            self.timeouts_in_a_row = 0

    def on_ack(self, ack: BatchAck) -> None:
        with self._lock:
            highest = max(self._high_water, self._publishing)
            if not self.acks or ack.incarnation != self.incarnation or ack.next_seq > highest + 1:
                self.ignored_acks += 1
                return
            now = self._clock()
            before = self.spool.oldest_held
            self.spool.forget_below(ack.next_seq)
            if ack.next_seq > before:
                self._last_progress = now
                self._timeout_s = self.ack_timeout_s
                self.timeouts_in_a_row = 0
            if ack.next_seq > self.next_to_send:
                self.next_to_send = ack.next_seq
                self._generation += 1
            elif ack.gap and now - self._last_gap_rewind >= self.gap_rewind_interval_s:
                self._last_gap_rewind = now
                self.gap_rewinds += 1
                self._rewind(ack.next_seq, now)

    def check_timeout(self) -> bool:
        """Rewind to the oldest held batch if published batches went unacknowledged too long."""
        with self._lock:
            if not self.acks:
                return False
            now = self._clock()
            oldest = self.spool.oldest_held
            outstanding = self.next_to_send > oldest and len(self.spool) > 0
            if not outstanding or now - self._last_progress < self._timeout_s:
                return False
            self.ack_timeouts += 1
            self.timeouts_in_a_row += 1
            self._timeout_s = min(2 * self._timeout_s, self.MAX_BACKOFF * self.ack_timeout_s)
            self._rewind(oldest, now)
            return True

    def _rewind(self, seq: int, now: float) -> None:
        self.next_to_send = seq
        self._generation += 1
        self._last_progress = now

    # -- sending ---------------------------------------------------------------------------------
    def next(self, timeout: float = 0.0) -> tuple[Held, int] | None:
        """The next batch to publish and the cursor generation to pass to `published`."""
        with self._lock:
            seq, generation = self.next_to_send, self._generation
        held = self.spool.first_from(seq, timeout)
        return (held, generation) if held is not None else None

    def publishing(self, held: Held) -> None:
        """`held` is being put now: the learner may acknowledge it (on the link's receiving thread)
        before the put returns and `published` is called, and that ack must count, or the last batch
        of a run would wait out the ack timeout and be sent twice (seen: issue 17)."""
        with self._lock:
            self._publishing = held.seq

    def published(self, held: Held, generation: int) -> None:
        """`held` went out; move the cursor past it unless an ack or a rewind moved it meanwhile."""
        with self._lock:
            self._publishing = -1
            self.published_batches += 1
            if held.seq <= self._high_water:
                self.resent_batches += 1
            else:
                self._high_water = held.seq
                # the ack timeout counts from the newest first publish: while new batches flow, a loss
                # shows as a gap at the learner, and a slow learner's late acks cause no resends
                self._last_progress = self._clock()
            if not self.acks:
                self.spool.forget_below(held.seq + 1, acked=False)
            if generation == self._generation:
                self.next_to_send = max(self.next_to_send, held.seq + 1)

    def done(self) -> bool:
        """Nothing left to deliver: nothing held (all acknowledged, or published to a version-2 learner)."""
        return len(self.spool) == 0
