"""Stopping a Steady process cleanly on Ctrl-C (SIGINT) or SIGTERM (docker stop, the launcher)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType


def on_stop_signals(callback: Callable[[], None]) -> None:
    """Call `callback` (which must only set a flag or an event) on SIGINT and SIGTERM, instead of
    raising KeyboardInterrupt somewhere in the middle of the work."""

    def handle(signum: int, frame: FrameType | None) -> None:
        callback()

    signal.signal(signal.SIGINT, handle)
    signal.signal(signal.SIGTERM, handle)


def stop_event() -> threading.Event:
    """An event that SIGINT or SIGTERM sets."""
    event = threading.Event()
    on_stop_signals(event.set)
    return event
