"""Numpy inference of stable-baselines3's ``ActorCriticPolicy`` (PPO / A2C, Box actions), torch-free.

Mirrors stable-baselines3 2.9.2: ``common.policies.ActorCriticPolicy`` with a ``FlattenExtractor``,
``common.torch_layers.MlpExtractor`` and the two Box distributions of ``common.distributions``,
``DiagGaussianDistribution`` (``use_sde=False``) and ``StateDependentNoiseDistribution``
(``use_sde=True``, ``learn_features=False``, optional ``TanhBijector`` when ``squash_output``).
Weights come from ``steady_learner.on_policy.export``.  With ``h_pi`` / ``h_vf`` the last hidden
layers of the separate ``pi`` / ``vf`` nets (``act(W_k ... act(W_0 obs + b_0) ... + b_k)``, the
observation itself for an empty net; float32 like SB3):

* mean ``mu = W_mu h_pi + b_mu`` (``action_net``); value ``V = W_v h_vf + b_v`` (``value_net``);
* Gaussian: ``std = exp(log_std)`` (``log_std`` is ``[action_dim]``);
  gSDE: ``std = sqrt((h_pi**2) @ sigma**2 + 1e-6)`` with ``sigma = get_std(log_std)``
  (:func:`steady_shared.exploration.gsde.sde_std`);
* sample stored by the rollout: Gaussian ``mu + std * eps``; gSDE ``mu + h_pi @ theta`` for the
  exploration matrix ``theta``, passed through ``tanh`` when ``squash_output``; the mode is ``mu``
  (``tanh(mu)`` when squashed);
* ``log_prob(a) = sum_j [-(x_j - mu_j)^2 / (2 std_j^2) - log std_j - log sqrt(2 pi)]`` with
  ``x = a``, or when squashed ``x = atanh(clip(a, -1 + eps32, 1 - eps32))`` minus
  ``sum_j log(1 - tanh(x_j)^2 + 1e-6)``;
* ``entropy = sum_j [0.5 + 0.5 log(2 pi) + log std_j]``; SB3 defines none when squashed;
* env action (what ``predict`` returns and ``collect_rollouts`` steps the env with):
  ``clip(a, low, high)``, or ``low + 0.5 (a + 1)(high - low)`` when squashed.

``ortho_init`` only changes initial weights, so it does not appear here. One observation at a time
(a rollout step) goes through :mod:`steady_shared.policies.single_step`. Loading and checking the
arrays, the MLP forward pass and the rescaling are shared with the SAC actor in
:mod:`steady_shared.policies.base`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from steady_shared.exploration.gsde import SDE_EPSILON, noise_variance
from steady_shared.finite import all_finite
from steady_shared.policies.base import (
    NumpyPolicy,
    PolicyConfigBase,
    check_activation,
    check_bools,
    check_shape,
    layer_sizes,
)
from steady_shared.policies.single_step import SingleStep

__all__ = ["ActorCriticConfig", "ActorCriticPolicy", "split_net_arch"]

_LOG_SQRT_2PI = math.log(math.sqrt(2.0 * math.pi))
_F32_EPS = np.float32(np.finfo(np.float32).eps)


def split_net_arch(net_arch: object) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """``(pi, vf)`` layer sizes for an SB3 2.9 ``net_arch`` as ``ActorCriticPolicy`` reads it.

    ``None`` is SB3's default ``dict(pi=[64, 64], vf=[64, 64])``; a list of ints is used for both
    nets; a dict gives each net its key (a missing key means no hidden layer); the deprecated
    ``[dict(pi=..., vf=...)]`` form is its first element.  ValueError for anything else.
    """
    if net_arch is None:
        return (64, 64), (64, 64)
    if isinstance(net_arch, list) and net_arch and isinstance(net_arch[0], dict):
        net_arch = net_arch[0]
    if isinstance(net_arch, Mapping):
        unknown = sorted(str(k) for k in net_arch if k not in ("pi", "vf"))
        if unknown:
            raise ValueError(f"net_arch dict accepts only the keys pi and vf; got {', '.join(unknown)}.")
        return layer_sizes("net_arch['pi']", net_arch.get("pi", [])), layer_sizes(
            "net_arch['vf']", net_arch.get("vf", [])
        )
    sizes = layer_sizes("net_arch", net_arch)
    return sizes, sizes


@dataclass(frozen=True)
class ActorCriticConfig(PolicyConfigBase):
    """Structure of an SB3 ``ActorCriticPolicy`` that the weight arrays do not carry.

    ``activation`` is one of :data:`~steady_shared.policies.base.SUPPORTED_ACTIVATIONS`; ``pi_arch`` /
    ``vf_arch`` are the hidden sizes of ``mlp_extractor.policy_net`` / ``value_net`` (tuples once
    built); ``use_sde`` selects gSDE over the diagonal Gaussian; ``use_expln``, ``full_std`` and
    ``squash_output`` are the gSDE options (``squash_output`` needs ``use_sde``, as in SB3).
    Validated on construction (ValueError naming the field).
    """

    activation: str
    pi_arch: Sequence[int]
    vf_arch: Sequence[int]
    use_sde: bool
    use_expln: bool = False
    full_std: bool = True
    squash_output: bool = False

    _WHAT = "actor-critic config"

    def __post_init__(self) -> None:
        check_activation(self.activation)
        object.__setattr__(self, "pi_arch", layer_sizes("pi_arch", self.pi_arch))
        object.__setattr__(self, "vf_arch", layer_sizes("vf_arch", self.vf_arch))
        check_bools(self, ("use_sde", "use_expln", "full_std", "squash_output"))
        if self.squash_output and not self.use_sde:
            raise ValueError("squash_output=True needs use_sde=True (as in stable-baselines3).")


class ActorCriticPolicy(NumpyPolicy[ActorCriticConfig]):
    """SB3 PPO/A2C ``ActorCriticPolicy`` inference (Box actions) with numpy in float32.

    Build it with :meth:`from_arrays`.  Arrays use torch's layout: ``pi.{i}.weight`` /
    ``vf.{i}.weight`` are ``[out, in]`` with biases ``[out]``, ``mu.weight`` is
    ``[action_dim, latent_pi]``, ``value.weight`` is ``[1, latent_vf]``, ``value.bias`` is ``[1]``;
    ``log_std`` is ``[action_dim]`` (Gaussian) or ``[latent_pi, action_dim]``
    (``[latent_pi, 1]`` without ``full_std``) for gSDE.  Every method takes one observation
    ``[obs_dim]`` or a batch ``[batch, obs_dim]`` and answers with the matching leading shape.
    "Actions" are in policy space (what SB3's rollout buffer stores); :meth:`env_action` turns
    them into what the env receives.
    """

    _CONFIG = ActorCriticConfig
    _CONFIG_NAME = "an ActorCriticConfig"
    _ARRAYS_NAME = "actor-critic"
    _FIRST_NET = "pi"
    _LATENT_NAME = "latent_pi"

    def __init__(
        self,
        arrays: Mapping[str, np.ndarray],
        config: ActorCriticConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> None:
        """Validate and load the arrays; prefer the equivalent :meth:`from_arrays`."""
        super().__init__(arrays, config, action_low, action_high)
        self._pi = self._layers("pi", len(config.pi_arch))
        self._vf = self._layers("vf", len(config.vf_arch))
        self._step = SingleStep(
            self._pi, self._activation, config.activation == "relu", self._mu, latent_noise=config.use_sde
        )
        self._v_wt = np.ascontiguousarray(self._arrays["value.weight"].T)
        self._v_wt.flags.writeable = False

    def _expected_names(self, config: ActorCriticConfig) -> list[str]:
        names = [f"pi.{i}.{p}" for i in range(len(config.pi_arch)) for p in ("weight", "bias")]
        names += [f"vf.{i}.{p}" for i in range(len(config.vf_arch)) for p in ("weight", "bias")]
        return [*names, "mu.weight", "mu.bias", "value.weight", "value.bias", "log_std"]

    def _architecture(self, config: ActorCriticConfig) -> str:
        return f"pi_arch {list(config.pi_arch)} and vf_arch {list(config.vf_arch)}"

    def _check_nets(self, arrs: Mapping[str, np.ndarray], config: ActorCriticConfig, obs_dim: int) -> int:
        latent_pi = self._check_net(arrs, "pi", config.pi_arch, obs_dim)
        self._latent_vf_dim = self._check_net(arrs, "vf", config.vf_arch, obs_dim)
        return latent_pi

    def _check_heads(
        self,
        arrs: Mapping[str, np.ndarray],
        config: ActorCriticConfig,
        obs_dim: int,
        latent_dim: int,
        action_dim: int,
    ) -> None:
        check_shape(arrs, "value.weight", (1, self._latent_vf_dim))
        check_shape(arrs, "value.bias", (1,))
        if config.use_sde:
            check_shape(arrs, "log_std", (latent_dim, action_dim if config.full_std else 1))
        else:
            check_shape(arrs, "log_std", (action_dim,))
        self._noise_dim = latent_dim if config.use_sde else 0
        self._log_std = arrs["log_std"]

    def _require_sde(self, what: str) -> None:
        if not self._config.use_sde:
            raise ValueError(f"{what} exists only with use_sde=True.")

    @property
    def latent_dim(self) -> int:
        """Size of the policy latent ``h_pi`` (rows of the gSDE exploration matrix)."""
        return self._latent_dim

    # ------------------------------------------------------------------ input checks
    def _obs(self, obs: np.ndarray) -> tuple[np.ndarray, bool]:
        x = self._check_obs(obs)
        return x.reshape(-1, self._obs_dim), x.ndim == 1

    def _per_obs(self, name: str, value: np.ndarray, batch: int, single: bool, width: int) -> np.ndarray:
        arr = np.asarray(value, dtype=np.float32)
        shape = (width,) if single else (batch, width)
        if arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}, expected {shape} to match the observations.")
        if not all_finite(arr):
            raise ValueError(f"{name} contains NaN or inf.")
        return arr.reshape(batch, width)

    @staticmethod
    def _out(arr: np.ndarray, single: bool) -> np.ndarray:
        return arr[0] if single else arr

    # ------------------------------------------------------------------ forward pass
    def _std(self, latent: np.ndarray) -> np.ndarray:
        if self._config.use_sde:
            variance = noise_variance(latent, self._sigma) + np.float32(SDE_EPSILON)
            return np.sqrt(variance).astype(np.float32)
        std = np.exp(self._arrays["log_std"])
        return np.broadcast_to(std, (latent.shape[0], self._action_dim)).astype(np.float32)

    def latent_pi(self, obs: np.ndarray) -> np.ndarray:
        """Policy latent ``h_pi`` (``mlp_extractor.forward_actor``)."""
        x, single = self._obs(obs)
        return self._out(self._mlp(x, self._pi), single)

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        """The distribution's mode in policy space: ``mu``, or ``tanh(mu)`` when squashed."""
        x = self._check_obs(obs, single_checked_later=True)
        if x.ndim == 1:  # a control step (an evaluation episode's): SingleStep's products
            self._step.latent(x)
            mu = self._step.mean()
            return np.tanh(mu) if self._config.squash_output else mu.copy()
        mu = self._mean(self._mlp(x, self._pi))
        return np.tanh(mu) if self._config.squash_output else mu

    def predict_deterministic(self, obs: np.ndarray) -> np.ndarray:
        """SB3's ``predict(obs, deterministic=True)``: :meth:`env_action` of :meth:`mean_action`."""
        return self.env_action(self.mean_action(obs))

    def value(self, obs: np.ndarray) -> np.ndarray:
        """Critic ``V(obs)`` (``predict_values`` without its trailing dim): scalar array or ``[batch]``."""
        x, single = self._obs(obs)
        v = self._mlp(x, self._vf) @ self._v_wt
        v += self._arrays["value.bias"]
        return self._out(v[:, 0], single)

    def action_std(self, obs: np.ndarray) -> np.ndarray:
        """Std of the (pre-squash) Gaussian per action dim (``distribution.stddev``)."""
        x, single = self._obs(obs)
        return self._out(self._std(self._mlp(x, self._pi)), single)

    def sde_action(self, obs: np.ndarray, exploration_matrix: np.ndarray) -> np.ndarray:
        """gSDE sample ``mu + h_pi @ theta`` (``tanh`` of it when squashed), what the rollout stores."""
        self._require_sde("sde_action")
        x = self._check_obs(obs, single_checked_later=True)
        theta = self._check_theta(exploration_matrix, finite=True)
        if x.ndim == 1:  # a rollout step: SingleStep's products, mu and the noise from one
            self._step.latent(x)
            mu, noise = self._step.mean_and_noise(theta)
            action = np.add(mu, noise)
        else:
            latent = self._mlp(x, self._pi)
            action = self._mean(latent) + latent @ theta
        return np.tanh(action, out=action) if self._config.squash_output else action

    def gaussian_action(self, obs: np.ndarray, eps: np.ndarray) -> np.ndarray:
        """Unstructured sample ``mu + std * eps`` for standard-normal ``eps`` shaped like the actions."""
        if self._config.use_sde:
            raise ValueError("gaussian_action is the use_sde=False sample; use sde_action with gSDE.")
        x, single = self._obs(obs)
        noise = self._per_obs("eps", eps, x.shape[0], single, self._action_dim)
        latent = self._mlp(x, self._pi)
        return self._out(self._mean(latent) + self._std(latent) * noise, single)

    def log_prob(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Log-likelihood of policy-space ``actions`` (``evaluate_actions``' log_prob), float32."""
        x, single = self._obs(obs)
        acts = self._per_obs("actions", actions, x.shape[0], single, self._action_dim)
        latent = self._mlp(x, self._pi)
        mu = self._mean(latent).astype(np.float64)
        std = self._std(latent).astype(np.float64)
        if self._config.squash_output:
            y = np.clip(acts, np.float32(-1.0) + _F32_EPS, np.float32(1.0) - _F32_EPS)
            gauss = (np.float32(0.5) * (np.log1p(y) - np.log1p(-y))).astype(np.float64)
        else:
            gauss = acts.astype(np.float64)
        logp = (-((gauss - mu) ** 2) / (2.0 * std**2) - np.log(std) - _LOG_SQRT_2PI).sum(axis=1)
        if self._config.squash_output:
            # float32 like torch: near |a| = 1 the correction is dominated by float32 rounding.
            g32 = gauss.astype(np.float32)
            one = np.float32(1.0)
            logp -= np.log(one - np.tanh(g32) ** 2 + np.float32(SDE_EPSILON)).astype(np.float64).sum(axis=1)
        return self._out(logp.astype(np.float32), single)

    def entropy(self, obs: np.ndarray) -> np.ndarray | None:
        """Entropy of the action distribution, or None when squashed (SB3 defines none there)."""
        if self._config.squash_output:
            return None
        x, single = self._obs(obs)
        std = self._std(self._mlp(x, self._pi)).astype(np.float64)
        ent = (0.5 + 0.5 * math.log(2.0 * math.pi) + np.log(std)).sum(axis=1)
        return self._out(ent.astype(np.float32), single)

    def env_action(self, actions: np.ndarray) -> np.ndarray:
        """What the env receives for policy-space ``actions``: clipped to the bounds, or rescaled
        from ``[-1, 1]`` when squashed (``predict`` and ``collect_rollouts`` for Box spaces)."""
        a = np.asarray(actions, dtype=np.float32)
        if a.ndim not in (1, 2) or a.shape[-1] != self._action_dim:
            raise ValueError(
                f"actions have shape {a.shape}, "
                f"expected ({self._action_dim},) or (batch, {self._action_dim})."
            )
        if not all_finite(a):
            raise ValueError("actions contain NaN or inf.")
        if self._config.squash_output:
            return self._rescale(a)
        clipped: np.ndarray = np.maximum(a, self._low)  # np.clip's result, without its Python wrapper
        np.minimum(clipped, self._high, out=clipped)
        return clipped
