"""One on-policy worker's exploration noise, drawn as stable-baselines3's PPO/A2C draw it.

gSDE (`use_sde`): `collect_rollouts` calls `reset_noise` at the start of every rollout and again
before step `n` (counted from the rollout start) whenever `sde_sample_freq > 0` and
`n % sde_sample_freq == 0`, so with `sde_sample_freq > 0` the matrix is drawn twice at step 0 (the
first draw is never acted with). `RolloutNoise` draws exactly as often: `1 + ceil(n_steps /
sde_sample_freq)` matrices per rollout (1 when `sde_sample_freq <= 0`). The diagonal Gaussian
(`use_sde` false) draws a fresh `eps` every step. Every draw comes from the worker's one seeded stream
(`np.random.default_rng(noise_seed)`; gSDE matrices through `GSDENoise`), until a reseed.
"""

from __future__ import annotations

import numpy as np
from steady_shared.exploration.gsde import GSDENoise
from steady_shared.policies.actor_critic import ActorCriticPolicy

__all__ = ["RolloutNoise"]


class RolloutNoise:
    """The worker's noise stream: `start_rollout`, then `before_step(n)` and `sample` every step."""

    def __init__(self, seed: int, sample_freq: int) -> None:
        self.sample_freq = int(sample_freq)
        self.noise_seed = int(seed)
        self.resamples = 0
        """Draws since the seed: exploration matrices (gSDE) or per-step eps (Gaussian)."""
        self._rng = np.random.default_rng(self.noise_seed)
        self._gsde: GSDENoise | None = None
        self._use_sde = False

    def reseed(self, seed: int) -> None:
        """Start a new stream from `seed` (the next rollout's draws come from it)."""
        self.noise_seed = int(seed)
        self.resamples = 0
        self._rng = np.random.default_rng(self.noise_seed)
        self._gsde = None

    def start_rollout(self, policy: ActorCriticPolicy) -> None:
        """Take the rollout's weights (their log_std) and, with gSDE, draw the rollout's first matrix."""
        self._use_sde = policy.config.use_sde
        if not self._use_sde:
            return
        if self._gsde is None:
            self._gsde = policy.new_noise(self.noise_seed)
        else:
            self._gsde.set_log_std(policy.arrays["log_std"])
        self._draw()

    def before_step(self, n: int) -> None:
        """SB3's in-rollout resample: before step `n` of the rollout when `n % sde_sample_freq == 0`."""
        if self._use_sde and self.sample_freq > 0 and n % self.sample_freq == 0:
            self._draw()

    def _draw(self) -> None:
        assert self._gsde is not None
        self._gsde.resample()
        self.resamples = self._gsde.resample_count

    def sample(self, policy: ActorCriticPolicy, obs: np.ndarray) -> np.ndarray:
        """The policy-space sample for (normalized) `obs`: `mu + h_pi @ theta` with the current matrix,
        or `mu + std * eps` with a fresh eps."""
        if self._use_sde:
            return policy.sde_action(obs, self.exploration_matrix)
        eps = self._rng.standard_normal(policy.action_dim, dtype=np.float32)
        self.resamples += 1
        return policy.gaussian_action(obs, eps)

    @property
    def exploration_matrix(self) -> np.ndarray:
        """The current gSDE matrix (RuntimeError before the first draw or without gSDE)."""
        if self._gsde is None:
            raise RuntimeError("no exploration matrix: the run does not use gSDE, or no rollout started")
        return self._gsde.exploration_matrix
