"""Which actors are alive (their Zenoh liveliness tokens) and whether those told to stop have left."""

from __future__ import annotations

import threading

import zenoh
from steady_shared.protocol.keys import Keys

DRAIN_GRACE_S = 0.3
"""After the last actor left, this long for what it sent last to arrive."""


class ActorPresence:
    """Liveliness bookkeeping (fed from Zenoh's callback thread, read by the main thread)."""

    def __init__(self, keys: Keys, drain_timeout_s: float) -> None:
        self.keys = keys
        self.drain_timeout_s = drain_timeout_s
        self._alive: set[str] = set()
        self._lock = threading.Lock()
        self._drain_since: float | None = None
        self._left_at: float | None = None

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        """Zenoh liveliness callback: an actor's token appeared or went away."""
        try:
            actor_id = self.keys.actor_from_alive_key(str(sample.key_expr))
        except ValueError:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(actor_id)
            else:
                self._alive.discard(actor_id)

    def alive(self) -> set[str]:
        """The actor ids whose tokens are up now."""
        with self._lock:
            return set(self._alive)

    def gone(self, now: float) -> bool:
        """True once every actor told to stop has left (its liveliness token is gone) and a short grace
        period has drained what it sent last, or `drain_timeout_s` after the first call: so that every
        transition an actor sent is received, even those that crossed the stop command."""
        if self._drain_since is None:
            self._drain_since = now
        if self.alive():
            self._left_at = None
            return now - self._drain_since >= self.drain_timeout_s
        if self._left_at is None:
            self._left_at = now
        return now - self._left_at >= DRAIN_GRACE_S
