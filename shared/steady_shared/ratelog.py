"""Logging that cannot flood: bad input from the network is logged, but not once per message."""

from __future__ import annotations

import logging
import time


class RateLimitedLog:
    """Logs the first `burst` events of each kind, then at most one line per `interval_s` per kind,
    saying how many were suppressed in between."""

    def __init__(self, logger: logging.Logger, *, burst: int = 5, interval_s: float = 10.0) -> None:
        self._logger = logger
        self._burst = burst
        self._interval_s = interval_s
        self._seen: dict[str, int] = {}
        self._suppressed: dict[str, int] = {}
        self._last: dict[str, float] = {}

    def warning(self, kind: str, message: str) -> None:
        """Log `message` under `kind` unless this kind has logged too much recently."""
        seen = self._seen.get(kind, 0) + 1
        self._seen[kind] = seen
        now = time.monotonic()
        if seen <= self._burst or now - self._last.get(kind, -1e18) >= self._interval_s:
            suppressed = self._suppressed.pop(kind, 0)
            suffix = f" ({suppressed} similar messages suppressed)" if suppressed else ""
            self._logger.warning("%s%s", message, suffix)
            self._last[kind] = now
        else:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
