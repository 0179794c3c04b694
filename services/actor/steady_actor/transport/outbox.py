"""A bounded FIFO between the control loop and a network thread that never blocks the producer."""

from __future__ import annotations

import threading
from collections import deque

from steady_shared.protocol.messages import EpisodeReport, TransitionBatch


class Outbox:
    """A bounded FIFO that never blocks the producer: when full, the oldest item is dropped and counted."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity must be >= 1, got {capacity}")
        self._items: deque[TransitionBatch | EpisodeReport] = deque()
        self._capacity = capacity
        self._cond = threading.Condition()
        self.dropped_batches = 0
        self.dropped_transitions = 0
        self.dropped_reports = 0

    def put(self, item: TransitionBatch | EpisodeReport) -> None:
        with self._cond:
            if len(self._items) >= self._capacity:
                dropped = self._items.popleft()
                if isinstance(dropped, TransitionBatch):
                    self.dropped_batches += 1
                    self.dropped_transitions += dropped.size
                else:
                    self.dropped_reports += 1
            self._items.append(item)
            self._cond.notify()

    def peek(self, timeout: float) -> TransitionBatch | EpisodeReport | None:
        """The oldest item without removing it (None after `timeout` seconds with nothing queued)."""
        with self._cond:
            if not self._items and timeout > 0:
                self._cond.wait(timeout)
            return self._items[0] if self._items else None

    def pop(self, item: TransitionBatch | EpisodeReport) -> None:
        """Remove `item` if it is still the oldest (it may have been dropped meanwhile)."""
        with self._cond:
            if self._items and self._items[0] is item:
                self._items.popleft()

    def queued_transitions(self) -> int:
        """Transitions in the queued batches."""
        with self._cond:
            return sum(item.size for item in self._items if isinstance(item, TransitionBatch))

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)
