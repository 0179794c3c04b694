"""The batches an actor holds until the learner acknowledges them (in memory; `spool_dir` persists them).

Every held batch is already encoded and numbered: sequence numbers are assigned by the spooler thread
when a batch is encoded (`spooler.py`), so a batch that cannot be encoded never gets a number and
never leaves a hole the learner would wait for. Held batches always form one run of consecutive
numbers `[oldest_held, next_seq)`: acknowledged batches leave from the front, and when the spool is
over its bounds (count or bytes) the oldest is dropped and counted, so `oldest_held` moves past it.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Held:
    """One encoded batch: its number, size and the bytes to publish."""

    seq: int
    transitions: int
    data: bytes
    oldest_held: int
    """The `oldest_held` written into `data` (-1: encoded for a version-2 learner)."""


class Spool:
    """Thread-safe store of held batches, bounded by count and bytes (the oldest is dropped when full)."""

    def __init__(self, max_batches: int, max_bytes: int) -> None:
        if max_batches < 1:
            raise ValueError(f"spool must hold at least 1 batch, got {max_batches}")
        if max_bytes < 1:
            raise ValueError(f"spool byte limit must be >= 1, got {max_bytes}")
        self.max_batches, self.max_bytes = max_batches, max_bytes
        self._held: deque[Held] = deque()
        self._bytes = 0
        self._next_seq = 0
        self._drop_floor = 0
        self._cond = threading.Condition()
        self.produced_batches = 0
        self.produced_transitions = 0
        self.acked_batches = 0
        self.acked_transitions = 0
        self.released_batches = 0
        self.released_transitions = 0
        """Forgotten after publishing without an acknowledgement (version-2 learner)."""
        self.dropped_batches = 0
        self.dropped_transitions = 0
        self.restored_batches = 0
        self.restored_transitions = 0

    # -- numbering -------------------------------------------------------------------------------
    def reserve(self) -> tuple[int, int]:
        """(seq, oldest_held) for the next batch to encode; `commit` it with the same seq."""
        with self._cond:
            seq = self._next_seq
            return seq, self._held[0].seq if self._held else seq

    def commit(self, held: Held) -> bool:
        """Hold an encoded batch; False if its seq is no longer the next one (encode it again)."""
        with self._cond:
            if held.seq != self._next_seq:
                return False
            self._append(held)
            self.produced_batches += 1
            self.produced_transitions += held.transitions
            self._cond.notify_all()
            return True

    def restore(self, entries: list[Held], next_seq: int) -> None:
        """Hold batches read back from disk (ascending, consecutive seqs) and continue at `next_seq`."""
        with self._cond:
            if self._held or self.produced_batches:
                raise RuntimeError("restore only into an empty, unused spool")
            for held in entries:
                self._append(held)
            self.restored_batches = len(self._held)
            self.restored_transitions = sum(h.transitions for h in self._held)
            self._next_seq = max(next_seq, self._held[-1].seq + 1 if self._held else 0)
            # the bytes on disk may name an older oldest_held than is true now: re-encode before sending
            self._drop_floor = self._held[0].seq if self._held else self._next_seq

    def _append(self, held: Held) -> None:
        if self._held and held.seq != self._held[-1].seq + 1:
            raise ValueError(f"batch {held.seq} does not follow {self._held[-1].seq}")
        self._held.append(held)
        self._bytes += len(held.data)
        self._next_seq = held.seq + 1
        while len(self._held) > 1 and (len(self._held) > self.max_batches or self._bytes > self.max_bytes):
            dropped = self._held.popleft()
            self._bytes -= len(dropped.data)
            self.dropped_batches += 1
            self.dropped_transitions += dropped.transitions
            self._drop_floor = dropped.seq + 1

    def count_dropped(self, batches: int, transitions: int) -> None:
        """Count batches given up outside the spool's own bounds (unreadable spool files)."""
        with self._cond:
            self.dropped_batches += batches
            self.dropped_transitions += transitions

    # -- forgetting ------------------------------------------------------------------------------
    def forget_below(self, seq: int, *, acked: bool = True) -> int:
        """Forget every held batch below `seq` (acknowledged, or released when `acked` is False); numbering
        continues at `seq` at least (a learner that expects more than this actor has numbered)."""
        forgotten = 0
        with self._cond:
            while self._held and self._held[0].seq < seq:
                held = self._held.popleft()
                self._bytes -= len(held.data)
                forgotten += 1
                if acked:
                    self.acked_batches += 1
                    self.acked_transitions += held.transitions
                else:
                    self.released_batches += 1
                    self.released_transitions += held.transitions
            if seq > self._next_seq:
                self._next_seq = seq
            if forgotten:
                self._cond.notify_all()
        return forgotten

    # -- reading ---------------------------------------------------------------------------------
    def first_from(self, seq: int, timeout: float = 0.0) -> Held | None:
        """The lowest held batch with number >= `seq` (or the oldest held, if `seq` is below it),
        waiting up to `timeout` seconds for one to be committed."""
        with self._cond:
            held = self._first_from(seq)
            if held is None and timeout > 0:
                self._cond.wait(timeout)
                held = self._first_from(seq)
            return held

    def _first_from(self, seq: int) -> Held | None:
        if not self._held:
            return None
        index = max(0, seq - self._held[0].seq)
        return self._held[index] if index < len(self._held) else None

    def replace(self, held: Held) -> None:
        """Swap in a re-encoded copy of a held batch (same seq), if it is still held."""
        with self._cond:
            if self._held and self._held[0].seq <= held.seq <= self._held[-1].seq:
                index = held.seq - self._held[0].seq
                self._bytes += len(held.data) - len(self._held[index].data)
                self._held[index] = held

    def wait_empty(self, timeout: float) -> bool:
        """Block up to `timeout` seconds until nothing is held; True if nothing is."""
        with self._cond:
            if self._held and timeout > 0:
                self._cond.wait_for(lambda: not self._held, timeout)
            return not self._held

    @property
    def oldest_held(self) -> int:
        """The lowest held seq; `next_seq` when nothing is held."""
        with self._cond:
            return self._held[0].seq if self._held else self._next_seq

    @property
    def next_seq(self) -> int:
        with self._cond:
            return self._next_seq

    @property
    def drop_floor(self) -> int:
        """Everything below this number is acknowledged or dropped; a held batch encoded with an
        `oldest_held` below it must be re-encoded before it is sent (the learner should count the
        dropped numbers lost, not wait for them)."""
        with self._cond:
            return self._drop_floor

    def pending(self) -> tuple[int, int]:
        """(batches, transitions) held and not yet acknowledged."""
        with self._cond:
            return len(self._held), sum(h.transitions for h in self._held)

    def __len__(self) -> int:
        with self._cond:
            return len(self._held)

    @property
    def held_bytes(self) -> int:
        with self._cond:
            return self._bytes
