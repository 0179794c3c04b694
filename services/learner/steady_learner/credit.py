"""The training credit the learner grants each actor (`Credit`, protocol version 5): the rate limiter
that holds a SAC run's update-to-data ratio whatever the number of actors (the role Reverb's
`SampleToInsertRatio` plays in Acme).

The main thread reads the inbox's hand-over marks (per actor, the next batch number below which
everything is settled and handed over) *before* it drains the hand-over. When, after that drain,
nothing is left to hand over and the algorithm is caught up (every gradient step owed is done and the
weights with them are published), every batch below those marks has been trained on: the learner
grants them. An actor compares its own steps from the granted batch number on with the run's
`max_lead_steps`; a free-running one waits beyond it (see `steady_actor.control.lead`).

A grant is sent when it moves, and repeated every `REPEAT_S` to the actors alive, so that an actor
that missed one (it subscribed late, or the learner restarted) is never left waiting.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from steady_shared.protocol.codec import encode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import Credit

REPEAT_S = 0.5
"""The latest grant to an actor alive is sent again after this long without a new one."""


class CreditGrants:
    """What has been granted to each actor, and the Credit messages that say so."""

    def __init__(self, keys: Keys, put: Callable[[str, bytes], None]) -> None:
        self.keys = keys
        self._put = put
        self._granted: dict[str, tuple[int, int]] = {}
        """Per actor id: (incarnation, trained_seq) last granted."""
        self._sent_at: dict[str, float] = {}
        self.grants_sent = 0

    def granted(self, actor_id: str) -> tuple[int, int] | None:
        return self._granted.get(actor_id)

    def grant(self, marks: dict[str, tuple[int, int]], now: float) -> None:
        """Grant every mark (read before the drain that trained on everything below it) that moved."""
        for actor_id, mark in marks.items():
            if self._granted.get(actor_id) != mark:
                self._granted[actor_id] = mark
                self._send(actor_id, now)

    def repeat(self, alive: Iterable[str], now: float) -> None:
        """Send the latest grant again to each actor in `alive` that got none for `REPEAT_S`."""
        for actor_id in alive:
            if actor_id in self._granted and now - self._sent_at.get(actor_id, -1e18) >= REPEAT_S:
                self._send(actor_id, now)

    def _send(self, actor_id: str, now: float) -> None:
        incarnation, trained_seq = self._granted[actor_id]
        message = Credit(
            run_id=self.keys.run_id, actor_id=actor_id, incarnation=incarnation, trained_seq=trained_seq
        )
        self._sent_at[actor_id] = now
        self._put(self.keys.credit(actor_id), encode(message))
        self.grants_sent += 1
