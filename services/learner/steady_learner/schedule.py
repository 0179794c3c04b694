"""When to train: the gradient-step debt that received env steps create, in SB3's terms.

ratio mode: every env step past `learning_starts` adds `updates_per_step` gradient steps (SB3's
gradient_steps / train_freq), paid as soon as the learner can while the robots keep moving.
episodic mode: each finished episode adds `updates_per_step * length` gradient steps once SB3 would
train (num_timesteps > learning_starts), paid before the next weights are published, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class UpdateSchedule:
    """Tracks gradient steps owed; pure arithmetic so it is tested on its own."""

    mode: str
    updates_per_step: float
    learning_starts: int
    owed: float = 0.0

    def on_steps(self, before: int, after: int) -> None:
        """The learner's step count went from `before` to `after` (ratio mode pays per step)."""
        if self.mode == "ratio":
            counted = max(0, after - max(before, self.learning_starts))
            self.owed += self.updates_per_step * counted

    def on_episode(self, length: int, num_timesteps: int) -> None:
        """An episode of `length` steps ended when the learner had `num_timesteps` steps."""
        if self.mode == "episodic" and num_timesteps > self.learning_starts:
            self.owed += self.updates_per_step * length

    def take(self, at_most: int) -> int:
        """Gradient steps to do now (whole steps only; the fraction stays owed)."""
        steps = min(at_most, int(self.owed))
        self.owed -= steps
        return steps
