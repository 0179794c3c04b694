"""A fast pass over a batch's values that every stored batch goes through before the exact checks.

A batch that fits the run meets three checks (`codec.check_batch_against_spaces`, `ValueBounds.check`,
`RunBounds.check`), which between them made about 24 numpy calls per batch: at 3-5 us per call on the
2-core machine the intake was measured on, more than the decode (issue 17). Every bound they apply to
a value is an interval, so they reduce to one interval per element of each field: observations and next
observations inside the intersection of the run's observation window and the absolute bound, actions
inside the action space (plus the tolerance) or within the absolute action bound, rewards within the
smaller of the absolute bound and the run's reward scale. `BatchScreen.passes` tests a batch against
those intervals with one ``min`` and one ``max`` per field (8 calls): first against the tightest
element's interval (exact for the usual box of one range per field: unbounded observations, a
symmetric action space), and only when that fails, per element (column minima and maxima).

It is a filter, not a second definition: a batch it passes also passes the exact checks (the same
comparisons, made on the extreme values instead of on every value), and a batch it does not pass is
judged by them, which name what is wrong. NaN makes a minimum or maximum NaN and fails the screen.
"""

from __future__ import annotations

import math

import numpy as np
from steady_shared.protocol.messages import BoxSpace, TransitionBatch


class _Interval:
    """Per-element bounds [low, high] of one field (float64 or, for SAC actions, float32 as the
    codec's check computes them), with the tightest element's bounds for the first test."""

    def __init__(self, low: np.ndarray, high: np.ndarray) -> None:
        self.low, self.high = low, high
        self.tightest_low = float(low.max()) if low.size else -math.inf
        self.tightest_high = float(high.min()) if high.size else math.inf
        self.loosest_low = float(low.min()) if low.size else -math.inf
        self.loosest_high = float(high.max()) if high.size else math.inf

    def holds(self, values: np.ndarray) -> bool:
        if not values.size:
            return True
        lowest, highest = values.min(), values.max()
        if lowest >= self.tightest_low and highest <= self.tightest_high:
            return True
        if not (lowest >= self.loosest_low and highest <= self.loosest_high):
            return False  # beyond every element's bounds, or NaN
        per_row = values.reshape(values.shape[0], -1)
        return bool(
            (per_row.min(axis=0) >= self.low.reshape(-1)).all()
            and (per_row.max(axis=0) <= self.high.reshape(-1)).all()
        )


class BatchScreen:
    """The intervals of one run's spaces and bounds (see the module docstring)."""

    def __init__(
        self,
        observation_space: BoxSpace,
        action_space: BoxSpace,
        *,
        observation_window: tuple[np.ndarray, np.ndarray],
        max_abs_observation: float,
        max_abs_action: float | None,
        action_tolerance: float,
    ) -> None:
        self.observation_space, self.action_space = observation_space, action_space
        window_low, window_high = observation_window
        self.observations = _Interval(
            np.maximum(window_low, -max_abs_observation), np.minimum(window_high, max_abs_observation)
        )
        if max_abs_action is None:  # the action space, with the codec's float32 arithmetic
            self.actions = _Interval(
                action_space.low - action_tolerance, action_space.high + action_tolerance
            )
        else:
            bounds = np.full(action_space.shape, max_abs_action)
            self.actions = _Interval(-bounds, bounds)

    def passes(self, batch: TransitionBatch, max_abs_reward: float) -> float | None:
        """The largest reward magnitude of the batch if every value lies inside its interval (the
        shapes are the spaces'), else None: judge it with the exact checks."""
        shape = self.observation_space.shape
        if (
            batch.observations.shape[1:] != shape
            or batch.next_observations.shape[1:] != shape
            or batch.actions.shape[1:] != self.action_space.shape
        ):
            return None
        if not (
            self.observations.holds(batch.observations)
            and self.observations.holds(batch.next_observations)
            and self.actions.holds(batch.actions)
        ):
            return None
        rewards = batch.rewards
        largest = max(float(rewards.max()), -float(rewards.min())) if rewards.size else 0.0
        return largest if largest <= max_abs_reward else None  # NaN compares False
