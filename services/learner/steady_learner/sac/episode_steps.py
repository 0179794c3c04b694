"""Episode lengths across batches, counted on the main thread in the order batches reach the buffer.

A batch may end several episodes or none; an episode may span batches. The running count per actor is
saved with checkpoints (it belongs to the buffer's contents, not to what the inbox has received) and
starts again when the actor starts another incarnation.
"""

from __future__ import annotations

from steady_shared.protocol.messages import TransitionBatch


class EpisodeSteps:
    """Steps since each actor's last episode end, as of the batches stored so far."""

    def __init__(self) -> None:
        self._open: dict[str, tuple[int, int]] = {}
        """actor id -> (incarnation, steps since its last episode end)."""

    def lengths(self, batch: TransitionBatch, take: int | None = None) -> list[int]:
        """Lengths of the episodes the first ``take`` transitions of ``batch`` complete, in order."""
        take = batch.size if take is None else take
        incarnation, open_steps = self._open.get(batch.actor_id, (batch.incarnation, 0))
        if incarnation != batch.incarnation:
            open_steps = 0
        ends = (batch.terminated[:take] | batch.truncated[:take]).nonzero()[0]
        lengths = []
        previous = -1
        for end in ends:
            lengths.append(open_steps + int(end) - previous)
            open_steps = 0
            previous = int(end)
        self._open[batch.actor_id] = (batch.incarnation, open_steps + take - 1 - previous)
        return lengths

    def to_dict(self) -> dict[str, list[int]]:
        return {actor: [inc, steps] for actor, (inc, steps) in self._open.items()}

    def restore(self, raw: dict[str, list[int]]) -> None:
        self._open = {actor: (int(pair[0]), int(pair[1])) for actor, pair in raw.items()}
