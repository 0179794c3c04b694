"""Run events for server-sent-event clients: a thread-safe fan-out hub with a short replay buffer.

Request threads, the Zenoh recorder thread and the supervisor publish; each SSE client owns an asyncio
queue on the server's event loop. A client that falls `CLIENT_QUEUE` events behind loses the oldest
ones and is told so (an event of type `lagged`). The last `buffer` events are kept so that a client
reconnecting with `Last-Event-ID` gets what it missed, as the SSE specification intends.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import threading
from collections import deque
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

CLIENT_QUEUE = 1000
EVENT_TYPES = ("state", "episode", "status", "worker", "learner", "lagged")


@dataclass(frozen=True)
class Event:
    id: int
    type: str
    run_id: str
    data: dict[str, Any]
    time: str = field(default_factory=lambda: datetime.now(UTC).isoformat())

    def sse(self) -> str:
        body = json.dumps({"run_id": self.run_id, "time": self.time, **self.data}, separators=(",", ":"))
        return f"id: {self.id}\nevent: {self.type}\ndata: {body}\n\n"


class Subscription:
    """One client's queue; `get` waits for the next event of its run (or of every run)."""

    def __init__(self, hub: EventHub, run_id: str | None, loop: asyncio.AbstractEventLoop) -> None:
        self.hub = hub
        self.run_id = run_id
        self.loop = loop
        self.queue: asyncio.Queue[Event] = asyncio.Queue(maxsize=CLIENT_QUEUE)
        self.lagged = 0

    def offer(self, event: Event) -> None:
        """Runs on the event loop: enqueue, dropping the oldest when full."""
        if self.queue.full():
            self.queue.get_nowait()
            self.lagged += 1
        self.queue.put_nowait(event)

    async def get(self, timeout_s: float) -> Event | None:
        try:
            return await asyncio.wait_for(self.queue.get(), timeout_s)
        except TimeoutError:
            return None

    def close(self) -> None:
        self.hub.unsubscribe(self)


class EventHub:
    def __init__(self, buffer: int = 1000) -> None:
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._recent: deque[Event] = deque(maxlen=buffer)
        self._subscribers: list[Subscription] = []
        self.published = 0

    def publish(self, type_: str, run_id: str, data: dict[str, Any]) -> Event:
        """Send an event to every subscriber of its run; callable from any thread."""
        with self._lock:
            event = Event(id=next(self._ids), type=type_, run_id=run_id, data=data)
            self._recent.append(event)
            subscribers = [s for s in self._subscribers if s.run_id in (None, run_id)]
            self.published += 1
        for sub in subscribers:
            try:
                sub.loop.call_soon_threadsafe(sub.offer, event)
            except RuntimeError:  # its loop is closed: the client is gone
                self.unsubscribe(sub)
        return event

    def subscribe(
        self, run_id: str | None, last_event_id: int | None = None
    ) -> tuple[Subscription, list[Event]]:
        """A new subscription and the buffered events after `last_event_id` (none if it is None)."""
        loop = asyncio.get_running_loop()
        sub = Subscription(self, run_id, loop)
        with self._lock:
            self._subscribers.append(sub)
            missed = (
                [e for e in self._recent if e.id > last_event_id and run_id in (None, e.run_id)]
                if last_event_id is not None
                else []
            )
        return sub, missed

    def unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            if sub in self._subscribers:
                self._subscribers.remove(sub)

    @property
    def subscribers(self) -> int:
        with self._lock:
            return len(self._subscribers)
