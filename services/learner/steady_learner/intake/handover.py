"""Stored batches on their way from the inbox thread to the main thread, in write-ahead-log order:
the bounded hand-over queue, and once it is empty, the batches the inbox spilled, read back from the
log (`spill`)."""

from __future__ import annotations

import logging
import queue

from steady_learner.intake.inbox import Handed
from steady_learner.intake.ingest import Ingest
from steady_learner.intake.spill import Spill

log = logging.getLogger(__name__)


class Handover:
    """The main thread's side of the hand-over (`queue` is the inbox's `accepted`)."""

    def __init__(self, ingest: Ingest, max_queued: int) -> None:
        self.ingest = ingest
        self.queue: queue.Queue[Handed] = queue.Queue(maxsize=max_queued)
        self.spill: Spill | None = None
        """Set once the write-ahead log is open and the inbox serves."""
        self.drained_position = -1
        """Write-ahead log position of the last batch taken from here."""

    def next(self, wait_s: float) -> Handed | None:
        """The next stored batch (waiting up to `wait_s` on the queue), or None when there is none yet."""
        item = self._next(wait_s)
        if item is not None:
            self.drained_position = max(self.drained_position, item[1])
        return item

    def _next(self, wait_s: float) -> Handed | None:
        try:
            return self.queue.get(timeout=wait_s) if wait_s > 0 else self.queue.get_nowait()
        except queue.Empty:
            pass
        spill = self.spill
        while spill is not None:
            record = spill.next_record(self.drained_position)
            if record is None:
                return None
            position, kind, body = record
            try:
                batch = self.ingest.replay(kind, body, position=position, counted=True)
            except ValueError as error:  # cannot happen for records this process wrote
                log.warning("spilled write-ahead log record at %d skipped: %s", position, error)
                batch = None
            spill.consumed(position, batch=batch is not None)
            if batch is not None:
                return batch, position
        return None

    def pending(self) -> bool:
        """Stored batches not yet taken (queued or spilled)."""
        return not self.queue.empty() or (self.spill is not None and self.spill.active)
