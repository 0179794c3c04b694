"""Live progress for the terminal, from what the learner publishes over Zenoh."""

from __future__ import annotations

import math
import threading
import time

import zenoh
from steady_shared.protocol.codec import ProtocolError, decode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import LearnerStatus


class ProgressView:
    """Subscribes to the learner's status and formats one line of progress."""

    def __init__(self, session: zenoh.Session, run_id: str) -> None:
        self._lock = threading.Lock()
        self.status: LearnerStatus | None = None
        self._history: list[tuple[float, int, int]] = []
        """(time, env steps, gradient steps) of the latest statuses."""
        self._sub = session.declare_subscriber(Keys(run_id).learner_status(), self._on_status)

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            status = decode(sample.payload.to_bytes(), expect=LearnerStatus)
        except ProtocolError:
            return
        with self._lock:
            self.status = status
            self._history.append((time.monotonic(), status.num_timesteps, status.n_updates))
            self._history = self._history[-10:]

    def _rate(self, index: int) -> float:
        with self._lock:
            if len(self._history) < 2:
                return 0.0
            first, last = self._history[0], self._history[-1]
        return (last[index] - first[index]) / (last[0] - first[0]) if last[0] > first[0] else 0.0

    def steps_per_s(self) -> float:
        """Env steps per second over the latest statuses."""
        return self._rate(1)

    def updates_per_s(self) -> float:
        """Gradient steps per second over the latest statuses."""
        return self._rate(2)

    def line(self) -> str:
        with self._lock:
            status = self.status
        if status is None:
            return "waiting for the learner..."
        metrics = status.metrics
        ret = metrics.get("rollout/ep_rew_last10", math.nan)
        cost = metrics.get("rollout/continuity_cost_last10", math.nan)
        owed = metrics.get("learner/owed_updates", 0.0)
        if status.num_timesteps >= status.total_timesteps and owed >= 1:
            rate = self.updates_per_s()
            eta = f", about {owed / rate:.0f} s left" if rate > 0 else ""
            pace = f"budget collected: training its last {owed:.0f} gradient steps ({rate:.0f}/s{eta})"
        elif status.num_timesteps >= status.total_timesteps:
            pace = "budget trained: final evaluation, then the actors stop"
        else:
            pace = f"{self.steps_per_s():.0f} env steps/s, {self.updates_per_s():.0f} updates/s"
        waited = metrics.get("lead/actor_wait_s")
        return (
            f"steps {status.num_timesteps}/{status.total_timesteps} | episodes {status.episodes} | "
            f"return (last 10) {ret:.1f} | continuity cost {cost:.2f} | {pace} | "
            f"updates {status.n_updates} | weights v{status.weights_version} | "
            + (f"actors waited {waited:.0f} s | " if waited is not None else "")
            + f"lost {status.counters.get('transport/lost', 0)}"
        )

    def close(self) -> None:
        self._sub.undeclare()
