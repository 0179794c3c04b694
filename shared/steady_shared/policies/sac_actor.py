"""Numpy forward pass of stable-baselines3's SAC actor with gSDE exploration (torch-free).

The learner trains ``stable_baselines3.SAC(..., use_sde=True)``; actors receive its actor weights
as plain float32 arrays (see ``steady_learner.sac.export``) and run this module instead of torch.
The computation is exactly SB3's, in float32 like SB3 itself:

* ``latent = act(W_k ... act(W_0 obs + b_0) ... + b_k)`` (``latent_pi``; an empty ``net_arch``
  makes the latent the observation itself, as SB3's ``create_mlp`` does);
* ``mu = clip(W_mu latent + b_mu, -clip_mean, clip_mean)`` (SB3's Hardtanh, skipped when
  ``clip_mean == 0``);
* noisy action ``tanh(mu + latent @ theta)`` with the gSDE exploration matrix ``theta``,
  deterministic action ``tanh(mu)``;
* TD3's actor (``steady_learner.td3``) is the same network without ``log_std`` (``deterministic``),
  and the paper's TD3 + gSDE adds the noise after the squashing: ``clip(tanh(mu) + latent @ theta,
  -1, 1)`` (``additive_sde``);
* rescaled to the env's bounds like ``BasePolicy.unscale_action``:
  ``low + 0.5 * (a + 1) * (high - low)``.

The single-observation path (:meth:`SACActorPolicy.act`, a control step) runs
:class:`~steady_shared.policies.single_step.SingleStep`: preallocated buffers, biases folded into the
products, ``mu`` and the noise from one product; it allocates only the returned action. Loading and
checking the arrays, the batched forward pass, the mean and the rescaling are shared with the PPO /
A2C policy in :mod:`steady_shared.policies.base`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from steady_shared.finite import all_finite
from steady_shared.policies.base import (
    SUPPORTED_ACTIVATIONS,
    NumpyPolicy,
    PolicyConfigBase,
    activate,
    check_activation,
    check_bools,
    check_shape,
    float32_array,
    layer_sizes,
)
from steady_shared.policies.single_step import SingleStep

__all__ = [
    "DISTRIBUTIONS",
    "LOG_STD_MAX",
    "LOG_STD_MIN",
    "SUPPORTED_ACTIVATIONS",
    "PolicyConfig",
    "SACActorPolicy",
    "activate",
    "float32_array",
]

#: Action distributions of the SAC actors the numpy policy reproduces:
#: ``sde_latent``: gSDE, the noise is ``latent @ theta`` (``SAC(use_sde=True)``, the default);
#: ``sde_obs``: the original SDE, the noise is ``obs @ theta`` (``steady_learner.sac.sde_obs``);
#: ``squashed_gaussian``: SAC's unstructured ``tanh(mu + std(s) * eps)`` (``SAC(use_sde=False)``);
#: ``deterministic``: TD3's ``tanh(mu)``, explored with action noise on the robot;
#: ``additive_sde``: the paper's TD3 + gSDE, ``clip(tanh(mu) + latent @ theta, -1, 1)``.
DISTRIBUTIONS: tuple[str, ...] = (
    "sde_latent",
    "sde_obs",
    "squashed_gaussian",
    "deterministic",
    "additive_sde",
)
SDE_DISTRIBUTIONS: tuple[str, ...] = ("sde_latent", "sde_obs", "additive_sde")
"""The distributions with a ``log_std`` parameter and an exploration matrix."""

#: SB3's clamp on the state-dependent log std of the unstructured (``use_sde=False``) SAC actor.
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


@dataclass(frozen=True)
class PolicyConfig(PolicyConfigBase):
    """Structure of an SB3 SAC gSDE actor that is not carried by the weight arrays themselves.

    ``activation`` is one of :data:`~steady_shared.policies.base.SUPPORTED_ACTIVATIONS`;
    ``clip_mean`` is the Hardtanh bound on
    the mean (0 disables the clip, as in SB3); ``use_expln`` / ``full_std`` are the gSDE std
    options; ``net_arch`` lists the hidden layer sizes of ``latent_pi`` (stored as a tuple so the
    config is immutable and hashable; any sequence of positive ints is accepted); ``distribution``
    is one of :data:`DISTRIBUTIONS` (the gSDE options are unused for ``squashed_gaussian``).
    All fields are validated on construction (ValueError naming the field).
    """

    activation: str
    clip_mean: float
    use_expln: bool
    full_std: bool
    net_arch: Sequence[int]
    distribution: str = "sde_latent"

    _WHAT = "policy config"

    def __post_init__(self) -> None:
        check_activation(self.activation)
        if (
            isinstance(self.clip_mean, bool)
            or not isinstance(self.clip_mean, int | float | np.integer | np.floating)
            or not math.isfinite(float(self.clip_mean))
            or self.clip_mean < 0
        ):
            raise ValueError(f"clip_mean must be a finite number >= 0 (0 = no clip); got {self.clip_mean!r}.")
        object.__setattr__(self, "clip_mean", float(self.clip_mean))
        check_bools(self, ("use_expln", "full_std"))
        object.__setattr__(self, "net_arch", layer_sizes("net_arch", self.net_arch))
        if not isinstance(self.distribution, str) or self.distribution not in DISTRIBUTIONS:
            raise ValueError(
                f"distribution must be one of {', '.join(DISTRIBUTIONS)}; got {self.distribution!r}."
            )


class SACActorPolicy(NumpyPolicy[PolicyConfig]):
    """SB3 SAC actor (gSDE variant) evaluated with numpy in float32.

    Build it with :meth:`from_arrays`.  Arrays use torch's layout: ``latent.{i}.weight`` is
    ``[net_arch[i], in]``, ``latent.{i}.bias`` is ``[net_arch[i]]``, ``mu.weight`` is
    ``[action_dim, latent_dim]``, ``mu.bias`` is ``[action_dim]`` and ``log_std`` is
    ``[latent_dim, action_dim]`` (``[latent_dim, 1]`` when ``full_std`` is false; ``obs_dim`` rows
    for ``sde_obs``); the ``squashed_gaussian`` actor has ``log_std.weight`` ``[action_dim,
    latent_dim]`` and ``log_std.bias`` ``[action_dim]`` instead.  The weights are
    copied and transposed once into contiguous float32 ``[in, out]`` matrices for the hot path.

    Methods accept one observation ``[obs_dim]`` or a batch ``[batch, obs_dim]``; the hot loop
    should call :meth:`act`.  An instance is not thread-safe (it reuses internal buffers).
    """

    _CONFIG = PolicyConfig
    _CONFIG_NAME = "a PolicyConfig"
    _ARRAYS_NAME = "policy"
    _FIRST_NET = "latent"
    _LATENT_NAME = "latent_dim"

    def __init__(
        self,
        arrays: Mapping[str, np.ndarray],
        config: PolicyConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> None:
        """Validate and load the arrays; prefer the equivalent :meth:`from_arrays`."""
        super().__init__(arrays, config, action_low, action_high)
        self._noise_from_obs = config.distribution == "sde_obs"
        self._noise_after_tanh = config.distribution == "additive_sde"
        if config.clip_mean > 0.0:
            self._clip_val = np.float32(config.clip_mean)
        self._hidden = self._layers("latent", len(config.net_arch))
        if config.distribution == "squashed_gaussian":
            self._ls_wt = np.ascontiguousarray(self._arrays["log_std.weight"].T)
            self._ls_b = self._arrays["log_std.bias"]
        else:
            self._ls_wt = np.zeros((self._latent_dim, 0), dtype=np.float32)
            self._ls_b = np.zeros(0, dtype=np.float32)
        self._ls_wt.flags.writeable = False
        self._step = SingleStep(
            self._hidden,
            self._activation,
            config.activation == "relu",
            self._mu,
            latent_noise=config.distribution in ("sde_latent", "additive_sde"),
        )
        self._noise_buf = np.empty(self._action_dim, dtype=np.float32)  # sde_obs: obs @ theta

    def _expected_names(self, config: PolicyConfig) -> list[str]:
        names = [f"latent.{i}.{p}" for i in range(len(config.net_arch)) for p in ("weight", "bias")]
        names += ["mu.weight", "mu.bias"]
        if config.distribution == "squashed_gaussian":
            return [*names, "log_std.weight", "log_std.bias"]
        return [*names, "log_std"] if config.distribution in SDE_DISTRIBUTIONS else names

    def _architecture(self, config: PolicyConfig) -> str:
        return f"net_arch {list(config.net_arch)}"

    def _check_nets(self, arrs: Mapping[str, np.ndarray], config: PolicyConfig, obs_dim: int) -> int:
        return self._check_net(arrs, "latent", config.net_arch, obs_dim)

    def _check_heads(
        self,
        arrs: Mapping[str, np.ndarray],
        config: PolicyConfig,
        obs_dim: int,
        latent_dim: int,
        action_dim: int,
    ) -> None:
        if config.distribution == "squashed_gaussian":
            check_shape(arrs, "log_std.weight", (action_dim, latent_dim))
            check_shape(arrs, "log_std.bias", (action_dim,))
            self._noise_dim = 0
            self._log_std = np.zeros((0, 1), dtype=np.float32)
            return
        if config.distribution == "deterministic":
            self._noise_dim = 0
            self._log_std = np.zeros((0, 1), dtype=np.float32)
            return
        self._noise_dim = obs_dim if config.distribution == "sde_obs" else latent_dim
        check_shape(arrs, "log_std", (self._noise_dim, action_dim if config.full_std else 1))
        self._log_std = arrs["log_std"]

    def _require_sde(self, what: str) -> None:
        if not self._noise_dim:
            raise ValueError(f"{what} exists only for the SDE distributions, not {self.distribution}.")

    # ------------------------------------------------------------------ properties
    @property
    def latent_dim(self) -> int:
        """Size of the last hidden layer (the gSDE features; ``obs_dim`` for an empty net_arch)."""
        return self._latent_dim

    @property
    def noise_dim(self) -> int:
        """Rows of the exploration matrix: ``latent_dim`` (gSDE), ``obs_dim`` (original SDE), 0 (none)."""
        return self._noise_dim

    @property
    def distribution(self) -> str:
        """The action distribution (one of :data:`DISTRIBUTIONS`)."""
        return self._config.distribution

    @property
    def log_std(self) -> np.ndarray:
        """The (g)SDE ``log_std`` parameter (read-only float32, ``[noise_dim, action_dim or 1]``)."""
        self._require_sde("log_std")
        return self._log_std

    # ------------------------------------------------------------------ forward pass
    def _squash_rescale(self, pre_tanh: np.ndarray) -> np.ndarray:
        np.tanh(pre_tanh, out=pre_tanh)
        return self._checked(self._rescale(pre_tanh))

    @staticmethod
    def _checked(action: np.ndarray) -> np.ndarray:
        if not all_finite(action):
            raise ValueError("policy produced a non-finite action (non-finite exploration matrix?).")
        return action

    def latent(self, obs: np.ndarray) -> np.ndarray:
        """Last hidden layer of ``latent_pi`` for ``obs`` (``[obs_dim]`` -> ``[latent_dim]``, or batched)."""
        x = self._check_obs(obs, single_checked_later=True)
        if x.ndim == 1:
            return self._step.latent(x).copy()
        return self._mlp(x, self._hidden) if self._hidden else x.copy()

    def mean_actions(self, latent: np.ndarray) -> np.ndarray:
        """Pre-tanh mean ``mu`` from a latent (SB3's ``actor.mu``, Hardtanh-clipped when clip_mean > 0)."""
        lat = np.asarray(latent, dtype=np.float32)
        if lat.ndim not in (1, 2) or lat.shape[-1] != self._latent_dim:
            raise ValueError(
                f"latent has shape {lat.shape}, "
                f"expected ({self._latent_dim},) or (batch, {self._latent_dim})."
            )
        return self._mean(lat)

    def act(self, obs: np.ndarray, exploration_matrix: np.ndarray | None = None) -> np.ndarray:
        """Env-unit action for ``obs``: ``rescale(tanh(mu + latent @ theta))``, or ``rescale(tanh(mu))``.

        ``exploration_matrix`` is the current gSDE matrix ``theta`` (``[latent_dim, action_dim]``,
        e.g. :attr:`GSDENoise.exploration_matrix`); ``None`` gives the deterministic action.  A batch
        of observations uses the same matrix for every row, like SB3 with a single matrix.  Returns
        a new float32 array; ValueError on a wrongly shaped or non-finite input.
        """
        x = self._check_obs(obs, single_checked_later=True)
        theta = None if exploration_matrix is None else self._check_theta(exploration_matrix)
        if x.ndim == 1:  # a control step: SingleStep's buffers, mu and the noise in one product
            self._step.latent(x)
            if theta is None or self._noise_from_obs:
                mu = self._step.mean()
                noise = None if theta is None else np.dot(x, theta, out=self._noise_buf)
            else:
                mu, noise = self._step.mean_and_noise(theta)
            self._hardtanh(mu)
        else:
            h = self._mlp(x, self._hidden)
            mu = self._mean(h)
            noise = None if theta is None else (x if self._noise_from_obs else h) @ theta
        if self._noise_after_tanh:  # TD3 + gSDE: the noise is added to the squashed action, then clipped
            np.tanh(mu, out=mu)
            if noise is not None:
                mu += noise
                np.clip(mu, -1.0, 1.0, out=mu)
            return self._checked(self._rescale(mu))
        if noise is not None:
            mu += noise
        return self._squash_rescale(mu)

    def mean_std(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pre-tanh mean and state-dependent std of the unstructured (``squashed_gaussian``) actor.

        ``std = exp(clip(W_std latent + b_std, LOG_STD_MIN, LOG_STD_MAX))`` as SB3's ``use_sde=False``
        actor; new float32 arrays ``[action_dim]`` (or batched).
        """
        if self.distribution != "squashed_gaussian":
            raise ValueError(f"mean_std needs the squashed_gaussian distribution, not {self.distribution}.")
        x = self._check_obs(obs, single_checked_later=True)
        h = self._step.latent(x).copy() if x.ndim == 1 else self._mlp(x, self._hidden)
        mu = self._mean(h)
        log_std = h @ self._ls_wt
        log_std += self._ls_b
        np.clip(log_std, LOG_STD_MIN, LOG_STD_MAX, out=log_std)
        return mu, np.exp(log_std)

    def gaussian_action(self, obs: np.ndarray, eps: np.ndarray) -> np.ndarray:
        """Env-unit unstructured action ``rescale(tanh(mu + std(s) * eps))`` for standard-normal ``eps``."""
        mu, std = self.mean_std(obs)
        e = np.asarray(eps, dtype=np.float32)
        if e.shape != mu.shape:
            raise ValueError(f"eps has shape {e.shape}, expected {mu.shape}.")
        std *= e
        mu += std
        return self._squash_rescale(mu)

    def deterministic_action(self, obs: np.ndarray) -> np.ndarray:
        """Env-unit deterministic action ``rescale(tanh(mu))`` (SB3's ``predict(deterministic=True)``)."""
        return self.act(obs, None)

    def noisy_action(self, obs: np.ndarray, exploration_matrix: np.ndarray) -> np.ndarray:
        """Env-unit gSDE action ``rescale(tanh(mu + latent @ theta))`` for the given matrix ``theta``."""
        if exploration_matrix is None:
            raise ValueError("noisy_action needs an exploration matrix; use deterministic_action for none.")
        return self.act(obs, exploration_matrix)
