"""Keeping a fixed control rate and measuring how well it was kept.

`RateKeeper` schedules ticks on absolute deadlines (t0 + k * period), sleeps until shortly before each
and spins the last `spin_s`, because `time.sleep` alone overshoots by tens to hundreds of microseconds.
A step that overruns by more than a period does not cause a burst of catch-up steps: the schedule
restarts from now (the late tick still reports its full lateness, and counts as an overrun).
`TickStats` turns tick times into the achieved rate and percentiles of the deviation from the schedule
(jitter) in fixed memory, for one episode (the episode report) or a whole run (the summary).
"""

from __future__ import annotations

import math
import time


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
    """Tick timing in fixed memory: tick count, first and last tick time, and a histogram of |lateness|.

    `add` is O(1) and allocates nothing (one log10 and one list increment), so a run of any length
    uses the same few kilobytes. Percentiles come from log-spaced bins, `BINS_PER_DECADE` per decade
    from `MIN_S` (1 us) to `MAX_S` (100 s): a percentile is the geometric middle of its bin, within
    `RELATIVE_ERROR` (about 2.3 %) of the exact value, or below 1 us when the value is. The maximum
    is exact.
    """

    MIN_S = 1e-6
    MAX_S = 100.0
    BINS_PER_DECADE = 50
    RELATIVE_ERROR = 10 ** (0.5 / BINS_PER_DECADE) - 1.0

    def __init__(self) -> None:
        decades = math.log10(self.MAX_S / self.MIN_S)
        self._nbins = round(decades * self.BINS_PER_DECADE) + 2  # [0, MIN_S), bins..., >= MAX_S
        self._bins = [0] * self._nbins
        self._scale = float(self.BINS_PER_DECADE)
        self._log_min = math.log10(self.MIN_S)
        self.reset()

    def reset(self) -> None:
        for i in range(self._nbins):
            self._bins[i] = 0
        self._n = 0
        self._first = 0.0
        self._last = 0.0
        self._max = 0.0

    def add(self, tick_time: float, lateness: float) -> None:
        late = abs(lateness)
        if self._n == 0:
            self._first = tick_time
        self._last = tick_time
        self._n += 1
        if late > self._max:
            self._max = late
        if late < self.MIN_S:
            index = 0
        else:
            index = 1 + int((math.log10(late) - self._log_min) * self._scale)
            if index >= self._nbins:
                index = self._nbins - 1
        self._bins[index] += 1

    @property
    def count(self) -> int:
        return self._n

    def span_s(self) -> float:
        """Seconds from the first tick to the last."""
        return self._last - self._first if self._n >= 2 else 0.0

    def achieved_hz(self) -> float:
        span = self.span_s()
        return (self._n - 1) / span if span > 0 else 0.0

    def lateness_percentile_s(self, q: float) -> float:
        """The q-th percentile (0..100) of |lateness| in seconds (0.0 with no ticks)."""
        if not 0.0 <= q <= 100.0:
            raise ValueError(f"percentile must be in [0, 100], got {q}")
        if self._n == 0:
            return 0.0
        rank = max(1, math.ceil(q / 100.0 * self._n))
        seen = 0
        for index, count in enumerate(self._bins):
            seen += count
            if seen >= rank:
                return min(self._bin_middle(index), self._max)
        return self._max

    def _bin_middle(self, index: int) -> float:
        if index == 0:
            return 0.0
        if index == self._nbins - 1:
            return self._max
        return float(10 ** (self._log_min + (index - 0.5) / self._scale))

    def jitter_p99_ms(self) -> float:
        return self.lateness_percentile_s(99) * 1000.0

    def max_lateness_s(self) -> float:
        return self._max
