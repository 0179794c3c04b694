"""Exploration strategies, sampled on the robot: each turns the local policy into the action to send.

One class per strategy of :mod:`steady_shared.exploration.strategies`, all with the same small interface
used by the control loop: :meth:`Explorer.start_episode` at every reset, :meth:`Explorer.on_policy` when new
weights are installed, :meth:`Explorer.resample_due` to tell the loop where a noise window starts (the
"resample" swap point) and :meth:`Explorer.action` once per training step. Deterministic evaluation
never goes through an explorer: it is ``policy.act(obs)``, mu(s), for every strategy.

All randomness comes from ``np.random.default_rng(noise_seed)``; :meth:`Explorer.reseed` starts a new
stream. Strategies that act on the normalised action (OU, low-pass) work in [-1, 1], the space SB3
adds action noise in, and clip there before rescaling to env units.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
from steady_shared.exploration.gsde import GSDENoise, NoiseSchedule
from steady_shared.exploration.lowpass import LowPassFilter
from steady_shared.exploration.ou import OrnsteinUhlenbeckNoise
from steady_shared.exploration.param_noise import AdaptiveParamNoise, action_distance
from steady_shared.exploration.strategies import STRATEGIES, Exploration
from steady_shared.policies.sac_actor import SACActorPolicy

__all__ = ["Explorer", "make_explorer"]

PARAM_NOISE_STATES = 256
"""Recent observations kept to measure the perturbed policy's distance in action space."""


class Explorer(ABC):
    """Base class: the noise seed, the draw counter and the helpers to (un)normalise actions."""

    name = ""

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int) -> None:
        self.low = np.asarray(low, dtype=np.float32)
        self.high = np.asarray(high, dtype=np.float32)
        self.action_dim = int(self.low.shape[0])
        self.noise_seed = int(seed)
        self.resamples = 0
        """Noise draws since the seed: exploration matrices, perturbations or per-step draws."""
        self._rng = np.random.default_rng(self.noise_seed)

    def reseed(self, seed: int) -> None:
        """Start a new noise stream from ``seed`` (takes effect at the next draw)."""
        self.noise_seed = int(seed)
        self.resamples = 0
        self._rng = np.random.default_rng(self.noise_seed)

    def start_episode(self) -> None:  # noqa: B027 - a hook: most strategies keep no episode state
        """Called at every episode start, before the first action."""

    def on_policy(self, policy: SACActorPolicy) -> None:  # noqa: B027 - a hook, like start_episode
        """Called whenever new weights are installed."""

    def resample_due(self, step: int) -> bool:
        """Whether a new noise window starts at ``step`` (the loop's "resample" swap point)."""
        return True

    @abstractmethod
    def action(self, policy: SACActorPolicy, obs: np.ndarray, step: int) -> np.ndarray:
        """The exploratory action in env units for ``obs`` at ``step`` of the episode."""

    def normalise(self, action: np.ndarray) -> np.ndarray:
        out: np.ndarray = (2.0 * (action - self.low) / (self.high - self.low) - 1.0).astype(np.float32)
        return out

    def unnormalise(self, scaled: np.ndarray) -> np.ndarray:
        clipped = np.clip(scaled, -1.0, 1.0)
        out: np.ndarray = (self.low + 0.5 * (clipped + 1.0) * (self.high - self.low)).astype(np.float32)
        return out


class GSDEExplorer(Explorer):
    """gSDE (``sde_latent`` policies) and the original SDE (``sde_obs``): one exploration matrix per
    window of ``sample_freq`` steps (or per episode); the policy applies it to its latent features or
    to the observation."""

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int, *, sample_freq: int, name: str) -> None:
        super().__init__(low, high, seed)
        self.name = name
        self.schedule = NoiseSchedule(sample_freq)
        self.noise: GSDENoise | None = None
        self._needs_matrix = True

    def reseed(self, seed: int) -> None:
        super().reseed(seed)
        self.noise = None
        self._needs_matrix = True

    def on_policy(self, policy: SACActorPolicy) -> None:
        if self.noise is None:
            self.noise = policy.new_noise(self.noise_seed)
        else:
            self.noise.set_log_std(policy.log_std)

    def resample_due(self, step: int) -> bool:
        return self._needs_matrix or self.schedule.should_resample(step)

    def action(self, policy: SACActorPolicy, obs: np.ndarray, step: int) -> np.ndarray:
        if self.noise is None:
            self.on_policy(policy)
        assert self.noise is not None
        if self.resample_due(step):
            self.noise.resample()
            self.resamples = self.noise.resample_count
            self._needs_matrix = False
        return policy.act(obs, self.noise.exploration_matrix)

    @property
    def exploration_matrix(self) -> np.ndarray | None:
        """The current matrix (None before the first draw)."""
        return None if self.noise is None or self._needs_matrix else self.noise.exploration_matrix


class GaussianExplorer(Explorer):
    """SAC's unstructured exploration: ``tanh(mu(s) + std(s) * eps)`` with a fresh eps every step."""

    name = "gaussian"

    def action(self, policy: SACActorPolicy, obs: np.ndarray, step: int) -> np.ndarray:
        eps = self._rng.standard_normal(self.action_dim, dtype=np.float32)
        self.resamples += 1
        return policy.gaussian_action(obs, eps)


class NormalExplorer(Explorer):
    """Gaussian action noise on the deterministic action (SB3's NormalActionNoise, TD3's usual
    exploration): ``clip(tanh(mu(s)) + sigma * eps, -1, 1)`` in [-1, 1], a fresh eps every step."""

    name = "normal"

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int, *, sigma: float) -> None:
        super().__init__(low, high, seed)
        self.sigma = np.float32(sigma)

    def action(self, policy: SACActorPolicy, obs: np.ndarray, step: int) -> np.ndarray:
        eps = self._rng.standard_normal(self.action_dim, dtype=np.float32)
        self.resamples += 1
        return self.unnormalise(self.normalise(policy.act(obs)) + self.sigma * eps)


class OUExplorer(Explorer):
    """Ornstein-Uhlenbeck noise on the deterministic action, in [-1, 1], reset to 0 every episode."""

    name = "ou"

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int, **params: float) -> None:
        super().__init__(low, high, seed)
        self._params = params
        self.noise = OrnsteinUhlenbeckNoise(self.action_dim, seed=self.noise_seed, **params)

    def reseed(self, seed: int) -> None:
        super().reseed(seed)
        self.noise = OrnsteinUhlenbeckNoise(self.action_dim, seed=self.noise_seed, **self._params)

    def start_episode(self) -> None:
        self.noise.reset()

    def action(self, policy: SACActorPolicy, obs: np.ndarray, step: int) -> np.ndarray:
        self.resamples += 1
        return self.unnormalise(self.normalise(policy.act(obs)) + self.noise.sample())


class NoNoiseExplorer(Explorer):
    """No exploration noise: mu(s) only."""

    name = "none"

    def action(self, policy: SACActorPolicy, obs: np.ndarray, step: int) -> np.ndarray:
        return policy.act(obs)


class ParamNoiseExplorer(Explorer):
    """Adaptive parameter-space noise (Plappert et al. 2017) on the actor's local copy of the weights.

    At each resample the scale is first adapted, from the distance in normalised action space between
    the current perturbed policy and the unperturbed one on the last observations seen (baselines
    measures it on a replay batch; the robot has only its recent states), then the hidden and mean
    layers are perturbed anew. The state-dependent std layer is left alone: the actions are the
    perturbed policy's deterministic ones.
    """

    name = "param_noise"

    def __init__(
        self,
        low: np.ndarray,
        high: np.ndarray,
        seed: int,
        *,
        sigma: float,
        desired_action_stddev: float,
        adoption_coefficient: float,
        sample_freq: int,
    ) -> None:
        super().__init__(low, high, seed)
        self._params = {
            "initial_stddev": sigma,
            "desired_action_stddev": desired_action_stddev,
            "adoption_coefficient": adoption_coefficient,
        }
        self.noise = AdaptiveParamNoise(seed=self.noise_seed, **self._params)
        self.schedule = NoiseSchedule(sample_freq)
        self.perturbed: SACActorPolicy | None = None
        self.last_distance = float("nan")
        self._states: deque[np.ndarray] = deque(maxlen=PARAM_NOISE_STATES)
        self._needs_perturbation = True

    def reseed(self, seed: int) -> None:
        super().reseed(seed)
        self.noise = AdaptiveParamNoise(seed=self.noise_seed, **self._params)
        self._needs_perturbation = True

    def on_policy(self, policy: SACActorPolicy) -> None:
        self._needs_perturbation = True  # never act with a perturbation of stale weights

    def resample_due(self, step: int) -> bool:
        return self._needs_perturbation or self.schedule.should_resample(step)

    def action(self, policy: SACActorPolicy, obs: np.ndarray, step: int) -> np.ndarray:
        if self.resample_due(step):
            self._perturb(policy)
        assert self.perturbed is not None
        self._states.append(np.asarray(obs, dtype=np.float32))
        return self.perturbed.act(obs)

    def _perturb(self, policy: SACActorPolicy) -> None:
        if self.perturbed is not None and self._states:
            states = np.stack(self._states)
            self.last_distance = action_distance(
                policy.act(states), self.perturbed.act(states), low=self.low, high=self.high
            )
            self.noise.adapt(self.last_distance)
        names = [name for name in policy.arrays if name.startswith(("latent.", "mu."))]
        arrays: Mapping[str, np.ndarray] = self.noise.perturb(policy.arrays, names)
        self.perturbed = SACActorPolicy.from_arrays(
            arrays, policy.config, policy.action_low, policy.action_high
        )
        self.resamples += 1
        self._needs_perturbation = False
        self._states.clear()


class LowPassExplorer(Explorer):
    """The paper's robot baseline: unstructured Gaussian actions through a Butterworth low-pass filter
    (in [-1, 1], reset to rest at every episode start)."""

    name = "lowpass"

    def __init__(
        self, low: np.ndarray, high: np.ndarray, seed: int, *, cutoff_hz: float, order: int, sample_hz: float
    ) -> None:
        super().__init__(low, high, seed)
        self.filter = LowPassFilter(self.action_dim, cutoff_hz=cutoff_hz, sample_hz=sample_hz, order=order)

    def start_episode(self) -> None:
        self.filter.reset()

    def action(self, policy: SACActorPolicy, obs: np.ndarray, step: int) -> np.ndarray:
        eps = self._rng.standard_normal(self.action_dim, dtype=np.float32)
        self.resamples += 1
        raw = self.normalise(policy.gaussian_action(obs, eps))
        return self.unnormalise(self.filter(raw))


def make_explorer(
    name: str,
    params: Mapping[str, Any],
    *,
    seed: int,
    low: np.ndarray,
    high: np.ndarray,
    control_hz: float,
    env_dt: float | None,
    sample_freq: int | None = None,
    run_sample_freq: int = -1,
) -> Explorer:
    """The explorer for a run's strategy (validated again here: the parameters came over the network).

    ``sample_freq`` overrides the strategy's resample interval (the actor's --sde-sample-freq) and
    ``run_sample_freq`` (the run's ``sde_sample_freq``) fills one the parameters leave unset; the
    low-pass filter runs at ``sample_hz``, else the control rate, else the env's own step ``env_dt``.
    """
    given = dict(params)
    if sample_freq is not None and name in STRATEGIES and "sample_freq" in STRATEGIES[name].defaults:
        given["sample_freq"] = sample_freq
    exploration = Exploration.parse(name, given, sde_sample_freq=run_sample_freq)
    p = exploration.params
    if exploration.name in ("gsde", "sde_obs"):
        return GSDEExplorer(low, high, seed, sample_freq=exploration.sample_freq, name=exploration.name)
    if exploration.name == "gaussian":
        return GaussianExplorer(low, high, seed)
    if exploration.name == "normal":
        return NormalExplorer(low, high, seed, sigma=float(p["sigma"]))
    if exploration.name == "ou":
        return OUExplorer(
            low, high, seed, sigma=float(p["sigma"]), theta=float(p["theta"]), dt=float(p["dt"])
        )
    if exploration.name == "param_noise":
        return ParamNoiseExplorer(
            low,
            high,
            seed,
            sigma=float(p["sigma"]),
            desired_action_stddev=float(p["desired_action_stddev"]),
            adoption_coefficient=float(p["adoption_coefficient"]),
            sample_freq=exploration.sample_freq,
        )
    if exploration.name == "lowpass":
        rate = float(p["sample_hz"]) or control_hz or (1.0 / env_dt if env_dt else 0.0)
        if rate <= 0:
            raise ValueError(
                "lowpass needs a sampling rate: set sample_hz, a control rate, or an env with dt"
            )
        return LowPassExplorer(
            low, high, seed, cutoff_hz=float(p["cutoff_hz"]), order=int(p["order"]), sample_hz=rate
        )
    return NoNoiseExplorer(low, high, seed)
