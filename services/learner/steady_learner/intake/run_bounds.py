"""Bounds that follow the run: observations near the run's observation space, rewards near the scale
the run has seen (issue 18: observations and rewards of 9.9e5, inside the absolute bounds of
`bounds.ValueBounds`, were trained on and the critic's loss reached 2.8e11).

- **Observations**: each element with finite bounds must lie within ``observation_slack`` widths of
  its range: ``[low - s * w, high + s * w]`` with ``w = max(high - low, 1)``. One width by default:
  Pendulum's angular velocity, declared [-8, 8], is refused beyond +-24. Real sensors overshoot their
  declared ranges (the codec deliberately does not range-check), but not by whole ranges. Unbounded
  elements keep only the absolute bound. Refused as ``outside_observation_space``.
- **Rewards**: once the run has accepted ``warmup_transitions`` transitions, a reward beyond
  ``reward_scale_factor`` times the largest magnitude accepted so far (at least 1) is refused as
  ``reward_scale``; 1,000 times by default, so a sparse success reward far above the shaping terms
  still passes. During the warm-up only the absolute bound applies (the scale is learned then).
  The scale is saved with each checkpoint (`to_dict`) and learned on from the write-ahead log a
  restarted learner replays.

A refused batch takes its sequence number and is counted (`transport/rejected/<kind>`,
`transport/rejected_transitions`), as every content refusal is (docs/protocol.md 6b).
"""

from __future__ import annotations

import math

import numpy as np
from steady_shared.protocol.messages import BoxSpace, TransitionBatch

from steady_learner.intake.bounds import OutOfBounds

DEFAULT_OBSERVATION_SLACK = 1.0
DEFAULT_REWARD_SCALE_FACTOR = 1000.0
DEFAULT_WARMUP_TRANSITIONS = 1000


class RunBounds:
    """The run's observation window and reward scale; `check` a batch, `learn` from a stored one."""

    def __init__(
        self,
        *,
        observation_slack: float = DEFAULT_OBSERVATION_SLACK,
        reward_scale_factor: float = DEFAULT_REWARD_SCALE_FACTOR,
        warmup_transitions: int = DEFAULT_WARMUP_TRANSITIONS,
    ) -> None:
        for name, value in (
            ("observation_slack", observation_slack),
            ("reward_scale_factor", reward_scale_factor),
        ):
            if not value > 0:  # inf allowed: that check off
                raise ValueError(f"{name} must be > 0 (inf: off), got {value}")
        if warmup_transitions < 0:
            raise ValueError(f"warmup_transitions must be >= 0, got {warmup_transitions}")
        self.observation_slack = observation_slack
        self.reward_scale_factor = reward_scale_factor
        self.warmup_transitions = warmup_transitions
        self.reward_scale = 0.0
        """Largest reward magnitude in the stored batches."""
        self.seen = 0
        """Transitions stored (and learned from)."""
        self._window: tuple[np.ndarray, np.ndarray] | None = None
        self._space: BoxSpace | None = None

    def observation_window(self, space: BoxSpace) -> tuple[np.ndarray, np.ndarray]:
        """Per-element (low, high), float64, that observations of this space must lie in (infinite
        for unbounded elements, and for all with ``observation_slack`` inf)."""
        if self._space is not space:
            low, high = space.low.astype(np.float64), space.high.astype(np.float64)
            with np.errstate(invalid="ignore", over="ignore"):
                slack = self.observation_slack * np.maximum(high - low, 1.0)
                lo, hi = low - slack, high + slack
            finite = np.isfinite(low) & np.isfinite(high)
            self._window = (np.where(finite, lo, -np.inf), np.where(finite, hi, np.inf))
            self._space = space
        assert self._window is not None
        return self._window

    def reward_bound(self) -> float:
        """The largest reward magnitude a batch may hold now (inf during the warm-up)."""
        if self.seen < self.warmup_transitions or math.isinf(self.reward_scale_factor):
            return math.inf
        return self.reward_scale_factor * max(self.reward_scale, 1.0)

    def check(self, batch: TransitionBatch, observation_space: BoxSpace) -> None:
        """Raise OutOfBounds (with its kind) if the batch leaves the run's window."""
        if not math.isinf(self.observation_slack):
            lo, hi = self.observation_window(observation_space)
            for field in ("observations", "next_observations"):
                values = getattr(batch, field)
                outside = (values < lo) | (values > hi)
                if outside.any():
                    count = int(np.count_nonzero(outside))
                    raise OutOfBounds(
                        f"transition_batch.{field}: {count} value{'s' if count != 1 else ''} more than "
                        f"{self.observation_slack:g} range width(s) outside the observation space",
                        kind="outside_observation_space",
                    )
        bound = self.reward_bound()
        rewards = batch.rewards
        if rewards.size and (largest := float(np.abs(rewards).max())) > bound:
            raise OutOfBounds(
                f"transition_batch.rewards: largest magnitude {largest:g} is more than "
                f"{self.reward_scale_factor:g} times the run's reward scale so far ({self.reward_scale:g})",
                kind="reward_scale",
            )

    def to_dict(self) -> dict[str, float]:
        """What a checkpoint keeps: the scale and the transitions it was learned from."""
        return {"reward_scale": self.reward_scale, "seen": float(self.seen)}

    def restore(self, saved: dict[str, float]) -> None:
        self.reward_scale = max(0.0, float(saved.get("reward_scale", 0.0)))
        self.seen = max(0, int(saved.get("seen", 0)))

    def learn(self, batch: TransitionBatch, largest_reward: float | None = None) -> None:
        """A stored batch: its rewards are part of the run's scale (`largest_reward`: their largest
        magnitude, when the caller has it already)."""
        if largest_reward is None and batch.rewards.size:
            largest_reward = float(np.abs(batch.rewards).max())
        if largest_reward is not None:
            self.reward_scale = max(self.reward_scale, largest_reward)
        self.seen += batch.size
