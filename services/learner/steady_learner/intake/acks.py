"""Coalescing acknowledgements: at most one BatchAck per actor every `interval_s`, except urgent ones
(a duplicate or a gap), which go out at the next flush. Only the newest ack per actor is kept."""

from __future__ import annotations

from collections.abc import Callable

from steady_learner.intake.ingest import Ack


class AckCoalescer:
    """Collects `Ack`s from the inbox thread and hands the due ones to ``send`` on `flush`.

    The inbox flushes the write-ahead log before it calls `flush`, so nothing is acknowledged before
    it is on disk."""

    def __init__(self, send: Callable[[Ack], None], *, interval_s: float = 0.02) -> None:
        self._send = send
        self.interval_s = interval_s
        self._pending: dict[str, Ack] = {}
        self._urgent: set[str] = set()
        self._last_sent: dict[str, float] = {}

    def note(self, ack: Ack) -> None:
        current = self._pending.get(ack.actor_id)
        if current is not None and current.incarnation == ack.incarnation:
            ack = Ack(
                ack.actor_id,
                ack.incarnation,
                max(ack.next_seq, current.next_seq),
                gap=ack.gap or current.gap,
                urgent=ack.urgent or current.urgent,
            )
        self._pending[ack.actor_id] = ack
        if ack.urgent:
            self._urgent.add(ack.actor_id)

    @property
    def pending(self) -> int:
        return len(self._pending)

    def flush(self, now: float) -> int:
        """Send every urgent ack and every ack whose actor was last acked `interval_s` ago or more;
        return how many were sent."""
        sent = 0
        for actor_id in list(self._pending):
            if actor_id not in self._urgent and now - self._last_sent.get(actor_id, -1e18) < self.interval_s:
                continue
            ack = self._pending.pop(actor_id)
            self._urgent.discard(actor_id)
            self._last_sent[actor_id] = now
            self._send(ack)
            sent += 1
        return sent
