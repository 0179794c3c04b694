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

``ortho_init`` only changes initial weights, so it does not appear here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from steady_shared.exploration.gsde import SDE_EPSILON, GSDENoise, noise_variance, sde_std
from steady_shared.policies.sac_actor import SUPPORTED_ACTIVATIONS, activate, config_entries, float32_array

__all__ = ["ActorCriticConfig", "ActorCriticPolicy", "split_net_arch"]

_LOG_SQRT_2PI = math.log(math.sqrt(2.0 * math.pi))
_F32_EPS = np.float32(np.finfo(np.float32).eps)


def _sizes(name: str, value: object) -> tuple[int, ...]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"{name} must be a list of positive layer sizes; got {value!r}.")
    sizes = list(value)
    for size in sizes:
        if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
            raise ValueError(f"{name} must contain positive integers; got {size!r} in {sizes!r}.")
    return tuple(int(s) for s in sizes)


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
        return _sizes("net_arch['pi']", net_arch.get("pi", [])), _sizes(
            "net_arch['vf']", net_arch.get("vf", [])
        )
    sizes = _sizes("net_arch", net_arch)
    return sizes, sizes


@dataclass(frozen=True)
class ActorCriticConfig:
    """Structure of an SB3 ``ActorCriticPolicy`` that the weight arrays do not carry.

    ``activation`` is one of :data:`~steady_shared.policies.sac_actor.SUPPORTED_ACTIVATIONS`; ``pi_arch`` /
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

    _KEYS: ClassVar[tuple[str, ...]] = (
        "activation",
        "pi_arch",
        "vf_arch",
        "use_sde",
        "use_expln",
        "full_std",
        "squash_output",
    )

    def __post_init__(self) -> None:
        if not isinstance(self.activation, str) or self.activation not in SUPPORTED_ACTIVATIONS:
            raise ValueError(
                f"activation must be one of {', '.join(SUPPORTED_ACTIVATIONS)}; got {self.activation!r}."
            )
        object.__setattr__(self, "pi_arch", _sizes("pi_arch", self.pi_arch))
        object.__setattr__(self, "vf_arch", _sizes("vf_arch", self.vf_arch))
        for name in ("use_sde", "use_expln", "full_std", "squash_output"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"{name} must be a bool; got {value!r}.")
            object.__setattr__(self, name, bool(value))
        if self.squash_output and not self.use_sde:
            raise ValueError("squash_output=True needs use_sde=True (as in stable-baselines3).")

    def to_dict(self) -> dict[str, str | bool | list[int]]:
        """Plain JSON/msgpack-friendly form; :meth:`from_dict` inverts it."""
        return {
            "activation": self.activation,
            "pi_arch": list(self.pi_arch),
            "vf_arch": list(self.vf_arch),
            "use_sde": self.use_sde,
            "use_expln": self.use_expln,
            "full_std": self.full_std,
            "squash_output": self.squash_output,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ActorCriticConfig:
        """Build a config from :meth:`to_dict`'s output; ValueError on missing, unknown or bad keys."""
        return cls(**config_entries(d, cls._KEYS, "actor-critic config"))


def _expected_names(config: ActorCriticConfig) -> list[str]:
    names = [f"pi.{i}.{p}" for i in range(len(config.pi_arch)) for p in ("weight", "bias")]
    names += [f"vf.{i}.{p}" for i in range(len(config.vf_arch)) for p in ("weight", "bias")]
    return [*names, "mu.weight", "mu.bias", "value.weight", "value.bias", "log_std"]


def _check_shape(arrs: Mapping[str, np.ndarray], name: str, shape: tuple[int, ...]) -> None:
    if arrs[name].shape != shape:
        raise ValueError(f"{name} has shape {arrs[name].shape}, expected {shape}.")


class ActorCriticPolicy:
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

    def __init__(
        self,
        arrays: Mapping[str, np.ndarray],
        config: ActorCriticConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> None:
        """Validate and load the arrays; prefer the equivalent :meth:`from_arrays`."""
        if not isinstance(config, ActorCriticConfig):
            raise ValueError(f"config must be an ActorCriticConfig, got {type(config).__name__}.")
        if not isinstance(arrays, Mapping):
            raise ValueError(f"arrays must be a mapping of name to array, got {type(arrays).__name__}.")
        expected = _expected_names(config)
        missing = [k for k in expected if k not in arrays]
        if missing:
            raise ValueError(f"missing actor-critic array(s): {', '.join(missing)}.")
        unknown = sorted(str(k) for k in arrays if k not in expected)
        if unknown:
            raise ValueError(
                f"unexpected actor-critic array(s) {', '.join(unknown)} for pi_arch "
                f"{list(config.pi_arch)} and vf_arch {list(config.vf_arch)}."
            )
        arrs = {k: float32_array(k, arrays[k]) for k in expected}
        mu_w = arrs["mu.weight"]
        if mu_w.ndim != 2 or mu_w.shape[0] < 1 or mu_w.shape[1] < 1:
            raise ValueError(
                f"mu.weight must be a non-empty 2-D [action_dim, latent_pi] array, got {mu_w.shape}."
            )
        action_dim = int(mu_w.shape[0])
        if config.pi_arch:
            first = arrs["pi.0.weight"]
            if first.ndim != 2 or first.shape[1] < 1:
                raise ValueError(f"pi.0.weight must be a 2-D [out, obs_dim] array, got shape {first.shape}.")
            obs_dim = int(first.shape[1])
        else:
            obs_dim = int(mu_w.shape[1])
        latent_pi = self._check_net(arrs, "pi", config.pi_arch, obs_dim)
        latent_vf = self._check_net(arrs, "vf", config.vf_arch, obs_dim)
        _check_shape(arrs, "mu.weight", (action_dim, latent_pi))
        _check_shape(arrs, "mu.bias", (action_dim,))
        _check_shape(arrs, "value.weight", (1, latent_vf))
        _check_shape(arrs, "value.bias", (1,))
        if config.use_sde:
            _check_shape(arrs, "log_std", (latent_pi, action_dim if config.full_std else 1))
        else:
            _check_shape(arrs, "log_std", (action_dim,))
        low = float32_array("action_low", action_low)
        high = float32_array("action_high", action_high)
        for name, bound in (("action_low", low), ("action_high", high)):
            if bound.shape != (action_dim,):
                raise ValueError(f"{name} has shape {bound.shape}, expected ({action_dim},) from mu.weight.")
        if not (low < high).all():
            raise ValueError("action_low must be strictly below action_high in every dimension.")
        for frozen in (*arrs.values(), low, high):
            frozen.flags.writeable = False

        self._config = config
        self._arrays = arrs
        self._obs_dim = obs_dim
        self._action_dim = action_dim
        self._latent_pi_dim = latent_pi
        self._latent_vf_dim = latent_vf
        self._low = low
        self._high = high
        self._pi = [
            (np.ascontiguousarray(arrs[f"pi.{i}.weight"].T), arrs[f"pi.{i}.bias"])
            for i in range(len(config.pi_arch))
        ]
        self._vf = [
            (np.ascontiguousarray(arrs[f"vf.{i}.weight"].T), arrs[f"vf.{i}.bias"])
            for i in range(len(config.vf_arch))
        ]
        self._mu_wt = np.ascontiguousarray(mu_w.T)
        self._v_wt = np.ascontiguousarray(arrs["value.weight"].T)
        self._sigma = (
            sde_std(
                arrs["log_std"],
                use_expln=config.use_expln,
                full_std=config.full_std,
                latent_dim=latent_pi,
                action_dim=action_dim,
            )
            if config.use_sde
            else np.zeros((0, action_dim), dtype=np.float32)
        )
        self._sigma.flags.writeable = False

    @staticmethod
    def _check_net(arrs: Mapping[str, np.ndarray], prefix: str, sizes: Sequence[int], in_dim: int) -> int:
        for i, out_dim in enumerate(sizes):
            _check_shape(arrs, f"{prefix}.{i}.weight", (out_dim, in_dim))
            _check_shape(arrs, f"{prefix}.{i}.bias", (out_dim,))
            in_dim = out_dim
        return in_dim

    @classmethod
    def from_arrays(
        cls,
        arrays: Mapping[str, np.ndarray],
        config: ActorCriticConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> ActorCriticPolicy:
        """Build a policy from exported arrays; ValueError naming the offending array on any mismatch.

        Every array must be a finite floating-point numpy array (cast to float32), shaped as the
        class docstring says for ``config``; the bounds must be finite ``[action_dim]`` with
        ``low < high``.
        """
        return cls(arrays, config, action_low, action_high)

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> ActorCriticConfig:
        """The structural config this policy was built with."""
        return self._config

    @property
    def arrays(self) -> Mapping[str, np.ndarray]:
        """The weights in torch layout (read-only float32 arrays)."""
        return self._arrays

    @property
    def obs_dim(self) -> int:
        """Observation size."""
        return self._obs_dim

    @property
    def action_dim(self) -> int:
        """Number of action dims."""
        return self._action_dim

    @property
    def latent_dim(self) -> int:
        """Size of the policy latent ``h_pi`` (rows of the gSDE exploration matrix)."""
        return self._latent_pi_dim

    @property
    def action_low(self) -> np.ndarray:
        """Lower action bounds in env units (read-only float32)."""
        return self._low

    @property
    def action_high(self) -> np.ndarray:
        """Upper action bounds in env units (read-only float32)."""
        return self._high

    @property
    def sigma(self) -> np.ndarray:
        """Std of the gSDE exploration matrix ``[latent_dim, action_dim]`` (SB3's ``get_std``)."""
        self._require_sde("sigma")
        return self._sigma

    def new_noise(self, seed: int) -> GSDENoise:
        """A seeded :class:`~steady_shared.exploration.gsde.GSDENoise` sized and configured for this
        policy."""
        self._require_sde("new_noise")
        cfg = self._config
        return GSDENoise(
            self._arrays["log_std"],
            use_expln=cfg.use_expln,
            full_std=cfg.full_std,
            latent_dim=self._latent_pi_dim,
            action_dim=self._action_dim,
            seed=seed,
        )

    def _require_sde(self, what: str) -> None:
        if not self._config.use_sde:
            raise ValueError(f"{what} exists only with use_sde=True.")

    # ------------------------------------------------------------------ input checks
    def _obs(self, obs: np.ndarray) -> tuple[np.ndarray, bool]:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim not in (1, 2) or x.shape[-1] != self._obs_dim:
            raise ValueError(
                f"observation has shape {x.shape}, expected ({self._obs_dim},) or (batch, {self._obs_dim})."
            )
        if not np.isfinite(x).all():
            raise ValueError("observation contains NaN or inf.")
        return x.reshape(-1, self._obs_dim), x.ndim == 1

    def _per_obs(self, name: str, value: np.ndarray, batch: int, single: bool, width: int) -> np.ndarray:
        arr = np.asarray(value, dtype=np.float32)
        shape = (width,) if single else (batch, width)
        if arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}, expected {shape} to match the observations.")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or inf.")
        return arr.reshape(batch, width)

    @staticmethod
    def _out(arr: np.ndarray, single: bool) -> np.ndarray:
        return arr[0] if single else arr

    # ------------------------------------------------------------------ forward pass
    def _mlp(self, x: np.ndarray, layers: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        h = x
        for wt, b in layers:
            h = h @ wt
            h += b
            activate(self._config.activation, h, np.empty_like(h))
        return h

    def _mean(self, latent: np.ndarray) -> np.ndarray:
        mu: np.ndarray = latent @ self._mu_wt
        mu += self._arrays["mu.bias"]
        return mu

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
        x, single = self._obs(obs)
        mu = self._mean(self._mlp(x, self._pi))
        return self._out(np.tanh(mu) if self._config.squash_output else mu, single)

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
        x, single = self._obs(obs)
        theta = np.asarray(exploration_matrix, dtype=np.float32)
        if theta.shape != (self._latent_pi_dim, self._action_dim):
            raise ValueError(
                f"exploration matrix has shape {theta.shape}, "
                f"expected ({self._latent_pi_dim}, {self._action_dim})."
            )
        if not np.isfinite(theta).all():
            raise ValueError("exploration matrix contains NaN or inf.")
        latent = self._mlp(x, self._pi)
        action = self._mean(latent) + latent @ theta
        return self._out(np.tanh(action) if self._config.squash_output else action, single)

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
        if not np.isfinite(a).all():
            raise ValueError("actions contain NaN or inf.")
        if self._config.squash_output:
            out: np.ndarray = self._low + np.float32(0.5) * (a + np.float32(1.0)) * (self._high - self._low)
            return out.astype(np.float32)
        return np.clip(a, self._low, self._high)
