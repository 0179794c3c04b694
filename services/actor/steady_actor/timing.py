"""Keeping a fixed control rate and measuring how well it was kept.

`RateKeeper` schedules ticks on absolute deadlines (t0 + k * period), sleeps until shortly before each
and spins the last `spin_s`, because `time.sleep` alone overshoots by tens to hundreds of microseconds.
A step that overruns by more than a period does not cause a burst of catch-up steps: the schedule
restarts from now (the late tick still reports its full lateness, and counts as an overrun).
`TickStats` turns one episode's tick times into the achieved rate and the p99 deviation from the
schedule (jitter), which go into the episode report.
"""

from __future__ import annotations

import time

import numpy as np


class RateKeeper:
    """Waits for the next tick of a fixed-rate schedule; rate 0 means "as fast as the env goes"."""

    def __init__(self, hz: float, *, spin_s: float = 0.0003) -> None:
        if hz < 0:
            raise ValueError(f"control rate must be >= 0 Hz, got {hz}")
        self.period = 1.0 / hz if hz > 0 else 0.0
        self.spin_s = spin_s
        self._next: float | None = None
        self.overruns = 0

    def restart(self) -> None:
        """Forget the schedule (after an episode reset, whose duration is not part of the loop)."""
        self._next = None

    def wait(self) -> float:
        """Block until the next tick; return how late this tick starts, in seconds (0 when unpaced)."""
        now = time.perf_counter()
        if self.period == 0.0:
            return 0.0
        if self._next is None:
            self._next = now
            return 0.0
        target = self._next + self.period
        if now > target + self.period:  # overran by a whole period: restart the schedule from now
            self.overruns += 1
            self._next = now
            return now - target  # the tick is this late, and the statistics must say so
        remaining = target - now - self.spin_s
        if remaining > 0:
            time.sleep(remaining)
        while (now := time.perf_counter()) < target:
            pass
        self._next = target
        return now - target


class TickStats:
    """Per-episode timing: tick start times and their lateness against the schedule."""

    def __init__(self, capacity: int = 1024) -> None:
        self._times = np.empty(capacity)
        self._late = np.empty(capacity)
        self._n = 0

    def reset(self) -> None:
        self._n = 0

    def add(self, tick_time: float, lateness: float) -> None:
        if self._n == len(self._times):
            self._times = np.concatenate([self._times, np.empty(len(self._times))])
            self._late = np.concatenate([self._late, np.empty(len(self._late))])
        self._times[self._n] = tick_time
        self._late[self._n] = lateness
        self._n += 1

    @property
    def count(self) -> int:
        return self._n

    def span_s(self) -> float:
        """Seconds from the first tick to the last."""
        return float(self._times[self._n - 1] - self._times[0]) if self._n >= 2 else 0.0

    def achieved_hz(self) -> float:
        if self._n < 2:
            return 0.0
        span = self._times[self._n - 1] - self._times[0]
        return float((self._n - 1) / span) if span > 0 else 0.0

    def jitter_p99_ms(self) -> float:
        if self._n == 0:
            return 0.0
        return float(np.percentile(np.abs(self._late[: self._n]), 99) * 1000.0)

    def lateness(self) -> np.ndarray:
        return self._late[: self._n].copy()
