"""The actor's side of the learner's training credit (`Credit`, protocol version 5).

The spooler tells the ledger each batch number it gives and how many transitions that batch holds;
the link hands it every Credit of this actor's incarnation. Below the granted `trained_seq`, a batch
is trained on (or was dropped or refused and counted on both sides): its transitions are settled.
The control loop's lead is then its own recorded steps minus the settled ones (see `settled`), an
O(1) read per step.
"""

from __future__ import annotations

import threading
from collections import deque

from steady_shared.protocol.messages import Credit

NUMBERED_KEPT = 100_000
"""Numbered batches kept while waiting for credit (beyond them the oldest counts as settled: an
actor that far ahead is waiting anyway, and its lead stays far above any bound)."""


class CreditLedger:
    """Numbered batches not yet granted, and the transitions granted so far (this process's only)."""

    def __init__(self, incarnation: int) -> None:
        self.incarnation = incarnation
        self._lock = threading.Lock()
        self._numbered: deque[tuple[int, int]] = deque()
        self._trained_seq = 0
        self._granted = 0
        self.credits = 0
        """Credit messages of this incarnation taken."""
        self.granted_event = threading.Event()
        """Set whenever a grant moves (the loop waits on it)."""

    def numbered(self, seq: int, transitions: int) -> None:
        """The spooler gave batch number `seq` (of `transitions`) to a batch this process recorded."""
        with self._lock:
            if seq < self._trained_seq:
                self._granted += transitions
                return
            self._numbered.append((seq, transitions))
            if len(self._numbered) > NUMBERED_KEPT:
                self._granted += self._numbered.popleft()[1]

    def on_credit(self, credit: Credit) -> None:
        """Take a Credit (one of another incarnation, or an older one, changes nothing)."""
        if credit.incarnation != self.incarnation:
            return
        with self._lock:
            self.credits += 1
            if credit.trained_seq <= self._trained_seq:
                return
            self._trained_seq = credit.trained_seq
            while self._numbered and self._numbered[0][0] < credit.trained_seq:
                self._granted += self._numbered.popleft()[1]
        self.granted_event.set()

    @property
    def granted_transitions(self) -> int:
        """Transitions of this process's batches below the granted batch number."""
        with self._lock:
            return self._granted
