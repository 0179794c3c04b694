"""Where a synchronous round's time goes on the learner, per phase, as medians of recent rounds.

A round runs: version v published -> every worker's fragment of v stored and drained (`collect`,
which holds the workers' steps, the fragments' way over Zenoh and the intake) -> the update (`train`:
stacking, normalization, SB3's train behind the guard) -> v+1 exported, encoded and put (`publish`).
The workers add the weights' way back and the install; their side is each worker's barrier wait.
The medians go out as ``rollout/round_{collect,train,publish}_ms`` (issue 17: the critical path of
A2C's short rounds), and ``rollout/rounds_wall_s`` is the time from the first version's publish to
the last round trained: the run's training time without the process starts, the model build and the
final evaluation (what SB3's ``learn()`` is timed over in the benchmarks).
"""

from __future__ import annotations

from collections import deque

import numpy as np

KEPT_ROUNDS = 100


class RoundTiming:
    """Phase durations of the last `KEPT_ROUNDS` rounds; times are one monotonic clock's seconds."""

    def __init__(self) -> None:
        self._phases: dict[str, deque[float]] = {
            phase: deque(maxlen=KEPT_ROUNDS) for phase in ("collect", "train", "publish")
        }
        self._trained_at: float | None = None
        self._first_opened: float | None = None
        self._last_done: float | None = None

    def trained(self, opened: float, ready: float, done: float) -> None:
        """A round opened at `opened` was ready at `ready` and trained by `done`."""
        if opened > 0:  # 0: no version published by this process yet
            self._phases["collect"].append(ready - opened)
            if self._first_opened is None:
                self._first_opened = opened
        self._phases["train"].append(done - ready)
        self._trained_at = self._last_done = done

    def published(self, now: float) -> None:
        """The next version went out at `now` (after the round trained)."""
        if self._trained_at is not None:
            self._phases["publish"].append(now - self._trained_at)
            self._trained_at = None

    def metrics(self) -> dict[str, float]:
        out = {
            f"rollout/round_{phase}_ms": float(np.median(times)) * 1000.0
            for phase, times in self._phases.items()
            if times
        }
        if self._first_opened is not None and self._last_done is not None:
            out["rollout/rounds_wall_s"] = self._last_done - self._first_opened
        return out
