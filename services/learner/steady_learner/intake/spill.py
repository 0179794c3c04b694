"""Stored batches the inbox could not hand over because the main thread was busy (building the model,
writing a checkpoint): they are already in the write-ahead log, so the inbox only notes their
positions and the main thread reads them back from the log, in order, once the hand-over queue is
empty. Memory stays bounded and Zenoh is not blocked by a stall of a few seconds; past `max_batches`
spilled batches the inbox waits (and Zenoh's flow control reaches the actors).

Order is kept by one rule: while a spill is open, the inbox puts nothing into the hand-over queue, and
the main thread reads the spill only when that queue is empty.
"""

from __future__ import annotations

import logging
import threading

from steady_learner.intake.wal import WriteAheadLog

log = logging.getLogger(__name__)

DEFAULT_MAX_SPILLED_BATCHES = 16_384
"""About 1M transitions of 64-transition batches (~250 MB of log for HalfCheetah-sized batches)."""


class Spill:
    """Shared by the inbox (`add`, `note_queued`) and the main thread (`next_record`, `consumed`)."""

    def __init__(self, wal: WriteAheadLog, *, max_batches: int = DEFAULT_MAX_SPILLED_BATCHES) -> None:
        if max_batches < 0:
            raise ValueError(f"max_batches must be >= 0, got {max_batches}")
        self.wal = wal
        self.max_batches = max_batches
        self._lock = threading.Lock()
        self._active = False
        self._upto = -1
        self._batches = 0
        self._read_from = wal.begin()
        """Position the spill's records start after: the last batch handed over through the queue."""
        self.total = 0
        """Batches spilled since the start (for the status counters)."""

    @property
    def active(self) -> bool:
        with self._lock:
            return self._active

    def note_queued(self, position: int) -> None:
        """The inbox handed the batch ending at ``position`` through the queue."""
        with self._lock:
            self._read_from = max(self._read_from, position)

    def add(self, position: int) -> bool:
        """Spill the batch ending at ``position``; False when the spill is full (the inbox waits)."""
        with self._lock:
            if self._batches >= self.max_batches:
                return False
            self._active = True
            self._upto = max(self._upto, position)
            self._batches += 1
            self.total += 1
            return True

    def next_record(self, drained: int) -> tuple[int, int, bytes] | None:
        """The next spilled record after the main thread's ``drained`` position, or None when there
        is no open spill."""
        with self._lock:
            if not self._active:
                return None
            after = max(drained, self._read_from)
            if after >= self._upto:
                self._close()
                return None
            upto = self._upto
        record = self.wal.read_after(after)
        if record is None:  # every spilled record was written before it was spilled: a broken log
            log.error("write-ahead log unreadable after %d (spilled up to %d): spill abandoned", after, upto)
            with self._lock:
                self._close()
        return record

    def consumed(self, position: int, *, batch: bool) -> None:
        """The main thread took the record ending at ``position`` (a spilled batch, or a record of
        another kind between them); the spill closes once it reaches the last spilled position."""
        with self._lock:
            if batch:
                self._batches = max(0, self._batches - 1)
            self._read_from = max(self._read_from, position)
            if position >= self._upto:
                self._close()

    def _close(self) -> None:
        self._active = False
        self._batches = 0
