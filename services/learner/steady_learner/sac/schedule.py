"""When to train: the gradient steps that received env steps and episodes owe, in SB3's terms.

SB3's off-policy `learn()` alternates `collect_rollouts(train_freq)` and `train(gradient_steps)`: a
rollout is `n` env steps (`train_freq: n` or `[n, "step"]`) or `n` episodes (`[n, "episode"]`), and
after each one, if `num_timesteps > learning_starts`, it does `gradient_steps` updates, or with
`gradient_steps: -1` as many as the env steps the rollout collected. This schedule counts the same
rollouts over the transitions all actors deliver (a rollout of episodes counts episodes of any actor,
each with its own length), so after T steps and E episodes it owes exactly what SB3 would have done:

* `[n, "step"]`, k > 0: k per completed rollout j (j*n <= T) with j*n > learning_starts;
* `[n, "step"]`, -1: n per such rollout;
* `[n, "episode"]`, k > 0: k per n episodes, if the n-th ended after learning_starts steps;
* `[n, "episode"]`, -1: the summed length of those n episodes.

SB3 completes the rollout in progress when the budget runs out (it collects past it); the learner
cannot collect past the budget, so it pays that last partial rollout when the budget is reached (k, or
the steps it has): for step rollouts when the step count reaches the budget, for episode rollouts at
the next episode end reported (the learner reports the episodes the budget cut short as one).
`--updates-per-step r` replaces all this with r gradient steps per env step past learning_starts.

ratio mode pays what is owed as soon as the learner can, while the robots keep moving. episodic mode
holds step-rollout updates until an episode ends, so that every update of an episode is done before
the next weights are published (as in the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

from steady_shared.params.sac import OffPolicyParams


@dataclass
class UpdateSchedule:
    """Tracks gradient steps owed; pure arithmetic so it is tested on its own."""

    mode: str
    """ratio or episodic (see the module docstring)."""
    train_freq: int
    unit: str
    """step or episode."""
    gradient_steps: int
    """k >= 1, or -1 (as many as env steps collected in the rollout)."""
    learning_starts: int
    total_timesteps: int
    updates_per_step: float | None = None
    """If set, this many gradient steps per env step past learning_starts, instead of the rollouts."""
    owed: float = 0.0
    """Gradient steps due now."""
    held: float = 0.0
    """Gradient steps due at the next episode end (episodic mode)."""
    rollout_episodes: int = 0
    rollout_steps: int = 0
    """Episodes and their steps collected in the current episode rollout."""
    flushed: bool = False

    @classmethod
    def for_run(
        cls, params: OffPolicyParams, mode: str, updates_per_step: float | None = None
    ) -> UpdateSchedule:
        """The schedule of a run's hyperparameters (and the learner's --updates-per-step, if given)."""
        n, unit = params.train_every()
        return cls(
            mode=mode,
            train_freq=n,
            unit=unit,
            gradient_steps=params.gradient_steps,
            learning_starts=params.learning_starts,
            total_timesteps=params.n_timesteps,
            updates_per_step=updates_per_step,
        )

    def _due(self, steps: float) -> None:
        if self.mode == "episodic":
            self.held += steps
        else:
            self.owed += steps

    def on_steps(self, before: int, after: int) -> None:
        """The learner's step count went from `before` to `after`."""
        if self.updates_per_step is not None:
            counted = max(0, after - max(before, self.learning_starts))
            self._due(self.updates_per_step * counted)
        elif self.unit == "step":
            n = self.train_freq
            per_rollout = self.gradient_steps if self.gradient_steps > 0 else n
            # rollouts j with before < j*n <= after and j*n > learning_starts
            first = max(before // n, self.learning_starts // n) + 1
            last = after // n
            if last >= first:
                self._due(per_rollout * (last - first + 1))
        if after >= self.total_timesteps and (self.updates_per_step is not None or self.unit == "step"):
            self._flush(after)  # an episode rollout is paid at the episode end the learner reports next

    def on_episode(self, length: int, num_timesteps: int) -> None:
        """An episode of `length` steps ended when the learner had `num_timesteps` steps."""
        if self.updates_per_step is None and self.unit == "episode" and not self.flushed:
            self.rollout_episodes += 1
            self.rollout_steps += length
            if self.rollout_episodes >= self.train_freq:
                self._end_episode_rollout(num_timesteps)
        if num_timesteps >= self.total_timesteps:
            self._flush(num_timesteps)
        self.owed += self.held
        self.held = 0.0

    def _end_episode_rollout(self, num_timesteps: int) -> None:
        if num_timesteps > self.learning_starts:
            self.owed += self.gradient_steps if self.gradient_steps > 0 else self.rollout_steps
        self.rollout_episodes = self.rollout_steps = 0

    def _flush(self, num_timesteps: int) -> None:
        """The budget is reached: pay the rollout in progress (SB3 would complete it) and release
        what episodic mode holds (no episode end may follow)."""
        if self.flushed:
            return
        self.flushed = True
        if self.updates_per_step is None:
            if self.unit == "step":
                n = self.train_freq
                partial = num_timesteps % n
                if partial and (num_timesteps // n + 1) * n > self.learning_starts:
                    self.owed += self.gradient_steps if self.gradient_steps > 0 else partial
            elif self.rollout_episodes:
                self._end_episode_rollout(num_timesteps)
        self.owed += self.held
        self.held = 0.0

    def take(self, at_most: int) -> int:
        """Gradient steps to do now (whole steps only; the fraction stays owed)."""
        steps = min(at_most, int(self.owed))
        self.owed -= steps
        return steps
