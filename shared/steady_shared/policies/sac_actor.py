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
* rescaled to the env's bounds like ``BasePolicy.unscale_action``:
  ``low + 0.5 * (a + 1) * (high - low)``.

The single-observation path (:meth:`SACActorPolicy.act`) reuses preallocated buffers so a control
step allocates only its returned action (plus small temporaries for input checks).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from steady_shared.exploration.gsde import GSDENoise, sde_std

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

#: Activation names accepted by :class:`PolicyConfig`, matching the torch modules of the same role:
#: ``nn.ReLU``, ``nn.Tanh``, ``nn.ELU`` (alpha=1), ``nn.LeakyReLU`` (negative_slope=0.01),
#: ``nn.SiLU`` and ``nn.GELU`` (exact erf form, ``approximate="none"``).
SUPPORTED_ACTIVATIONS: tuple[str, ...] = ("relu", "tanh", "elu", "leaky_relu", "silu", "gelu")

#: Action distributions of the SAC actors the numpy policy reproduces:
#: ``sde_latent``: gSDE, the noise is ``latent @ theta`` (``SAC(use_sde=True)``, the default);
#: ``sde_obs``: the original SDE, the noise is ``obs @ theta`` (``steady_learner.sac.sde_obs``);
#: ``squashed_gaussian``: SAC's unstructured ``tanh(mu + std(s) * eps)`` (``SAC(use_sde=False)``).
DISTRIBUTIONS: tuple[str, ...] = ("sde_latent", "sde_obs", "squashed_gaussian")

#: SB3's clamp on the state-dependent log std of the unstructured (``use_sde=False``) SAC actor.
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0

_SQRT_HALF = math.sqrt(0.5)
_ERF = np.frompyfunc(math.erf, 1, 1)
# exp(-x) for x below this would overflow float32; SiLU is ~0 there anyway (x * e^x < 1e-33).
_SILU_EXP_CAP = np.float32(80.0)
_LEAKY_SLOPE = np.float32(0.01)


def float32_array(name: str, value: object) -> np.ndarray:
    """A float32 copy of a finite floating-point numpy array; ValueError naming ``name`` otherwise."""
    if not isinstance(value, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(value).__name__}.")
    if not np.issubdtype(value.dtype, np.floating):
        raise ValueError(f"{name} must be a floating-point array, got dtype {value.dtype}.")
    arr = value.astype(np.float32)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf (or values beyond float32 range).")
    return arr


def _is_int(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


@dataclass(frozen=True)
class PolicyConfig:
    """Structure of an SB3 SAC gSDE actor that is not carried by the weight arrays themselves.

    ``activation`` is one of :data:`SUPPORTED_ACTIVATIONS`; ``clip_mean`` is the Hardtanh bound on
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

    _KEYS: ClassVar[tuple[str, ...]] = (
        "activation",
        "clip_mean",
        "use_expln",
        "full_std",
        "net_arch",
        "distribution",
    )

    def __post_init__(self) -> None:
        if not isinstance(self.activation, str) or self.activation not in SUPPORTED_ACTIVATIONS:
            raise ValueError(
                f"activation must be one of {', '.join(SUPPORTED_ACTIVATIONS)}; got {self.activation!r}."
            )
        if (
            isinstance(self.clip_mean, bool)
            or not isinstance(self.clip_mean, int | float | np.integer | np.floating)
            or not math.isfinite(float(self.clip_mean))
            or self.clip_mean < 0
        ):
            raise ValueError(f"clip_mean must be a finite number >= 0 (0 = no clip); got {self.clip_mean!r}.")
        object.__setattr__(self, "clip_mean", float(self.clip_mean))
        for name in ("use_expln", "full_std"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"{name} must be a bool; got {value!r}.")
            object.__setattr__(self, name, bool(value))
        arch = self.net_arch
        if isinstance(arch, str | bytes) or not isinstance(arch, Sequence | np.ndarray):
            raise ValueError(f"net_arch must be a list of positive layer sizes; got {arch!r}.")
        sizes = list(arch)
        for size in sizes:
            if not _is_int(size) or size < 1:
                raise ValueError(f"net_arch must contain positive integers; got {size!r} in {sizes!r}.")
        object.__setattr__(self, "net_arch", tuple(int(s) for s in sizes))
        if not isinstance(self.distribution, str) or self.distribution not in DISTRIBUTIONS:
            raise ValueError(
                f"distribution must be one of {', '.join(DISTRIBUTIONS)}; got {self.distribution!r}."
            )

    def to_dict(self) -> dict[str, str | int | float | bool | list[int]]:
        """Plain JSON/msgpack-friendly form; :meth:`from_dict` inverts it."""
        return {
            "activation": self.activation,
            "clip_mean": self.clip_mean,
            "use_expln": self.use_expln,
            "full_std": self.full_std,
            "net_arch": list(self.net_arch),
            "distribution": self.distribution,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PolicyConfig:
        """Build a config from :meth:`to_dict`'s output; ValueError on missing, unknown or bad keys."""
        return cls(**config_entries(d, cls._KEYS, "policy config"))


def config_entries(d: object, keys: tuple[str, ...], what: str) -> dict[str, Any]:
    """The entries of a config mapping received from outside, exactly `keys`: ValueError naming
    `what` when it is not a mapping, or misses or adds a key."""
    if not isinstance(d, Mapping):
        raise ValueError(f"{what} must be a mapping, got {type(d).__name__}.")
    missing = [k for k in keys if k not in d]
    if missing:
        raise ValueError(f"{what} is missing key(s): {', '.join(missing)}.")
    unknown = sorted(str(k) for k in d if k not in keys)
    if unknown:
        raise ValueError(f"{what} has unknown key(s): {', '.join(unknown)}.")
    return {k: d[k] for k in keys}


def activate(name: str, x: np.ndarray, scratch: np.ndarray) -> None:
    """Apply activation ``name`` to ``x`` in place, using ``scratch`` (same shape) as workspace.

    Every formula reproduces torch's float32 result to ~1 ulp: ELU via ``expm1`` and LeakyReLU via
    ``x * 0.01`` on the negative side, each branch computed exactly (``max(x,0) + f(min(x,0))``).
    """
    if name == "relu":
        np.maximum(x, 0.0, out=x)
    elif name == "tanh":
        np.tanh(x, out=x)
    elif name == "elu":
        np.minimum(x, 0.0, out=scratch)
        np.expm1(scratch, out=scratch)
        np.maximum(x, 0.0, out=x)
        x += scratch
    elif name == "leaky_relu":
        np.minimum(x, 0.0, out=scratch)
        scratch *= _LEAKY_SLOPE
        np.maximum(x, 0.0, out=x)
        x += scratch
    elif name == "silu":
        np.negative(x, out=scratch)
        np.minimum(scratch, _SILU_EXP_CAP, out=scratch)
        np.exp(scratch, out=scratch)
        scratch += 1.0
        np.divide(x, scratch, out=x)
    elif name == "gelu":
        # numpy has no vectorised erf: math.erf per element (double precision, then float32).
        erf = np.asarray(_ERF(x.astype(np.float64) * _SQRT_HALF), dtype=np.float64)
        x *= (0.5 * (1.0 + erf)).astype(np.float32)
    else:  # unreachable: PolicyConfig validates the name
        raise ValueError(f"unsupported activation {name!r}")


class SACActorPolicy:
    """SB3 SAC actor (gSDE variant) evaluated with numpy in float32.

    Build it with :meth:`from_arrays`.  Arrays use torch's layout: ``latent.{i}.weight`` is
    ``[net_arch[i], in]``, ``latent.{i}.bias`` is ``[net_arch[i]]``, ``mu.weight`` is
    ``[action_dim, latent_dim]``, ``mu.bias`` is ``[action_dim]`` and ``log_std`` is
    ``[latent_dim, action_dim]`` (``[latent_dim, 1]`` when ``full_std`` is false).  The weights are
    copied and transposed once into contiguous float32 ``[in, out]`` matrices for the hot path.

    Methods accept one observation ``[obs_dim]`` or a batch ``[batch, obs_dim]``; the hot loop
    should call :meth:`act`.  An instance is not thread-safe (it reuses internal buffers).
    """

    def __init__(
        self,
        arrays: Mapping[str, np.ndarray],
        config: PolicyConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> None:
        """Validate and load the arrays; prefer the equivalent :meth:`from_arrays`."""
        if not isinstance(config, PolicyConfig):
            raise ValueError(f"config must be a PolicyConfig, got {type(config).__name__}.")
        if not isinstance(arrays, Mapping):
            raise ValueError(f"arrays must be a mapping of name to array, got {type(arrays).__name__}.")
        self._config = config
        n_hidden = len(config.net_arch)
        expected = [f"latent.{i}.{p}" for i in range(n_hidden) for p in ("weight", "bias")]
        gaussian = config.distribution == "squashed_gaussian"
        expected += ["mu.weight", "mu.bias"]
        expected += ["log_std.weight", "log_std.bias"] if gaussian else ["log_std"]
        missing = [k for k in expected if k not in arrays]
        if missing:
            raise ValueError(f"missing policy array(s): {', '.join(missing)}.")
        unknown = sorted(str(k) for k in arrays if k not in expected)
        if unknown:
            raise ValueError(
                f"unexpected policy array(s) {', '.join(unknown)} for net_arch {list(config.net_arch)}."
            )
        arrs = {k: self._as_float32(k, arrays[k]) for k in expected}

        mu_w = arrs["mu.weight"]
        if mu_w.ndim != 2 or mu_w.shape[0] < 1 or mu_w.shape[1] < 1:
            raise ValueError(
                f"mu.weight must be a non-empty 2-D [action_dim, latent_dim] array, got {mu_w.shape}."
            )
        action_dim = int(mu_w.shape[0])
        if n_hidden:
            w0 = arrs["latent.0.weight"]
            if w0.ndim != 2 or w0.shape[1] < 1:
                raise ValueError(f"latent.0.weight must be a 2-D [out, obs_dim] array, got shape {w0.shape}.")
            obs_dim = int(w0.shape[1])
        else:
            obs_dim = int(mu_w.shape[1])
        in_dim = obs_dim
        for i, out_dim in enumerate(config.net_arch):
            self._check_shape(arrs, f"latent.{i}.weight", (out_dim, in_dim))
            self._check_shape(arrs, f"latent.{i}.bias", (out_dim,))
            in_dim = out_dim
        latent_dim = in_dim
        self._check_shape(arrs, "mu.weight", (action_dim, latent_dim))
        self._check_shape(arrs, "mu.bias", (action_dim,))
        noise_dim = 0 if gaussian else obs_dim if config.distribution == "sde_obs" else latent_dim
        if gaussian:
            self._check_shape(arrs, "log_std.weight", (action_dim, latent_dim))
            self._check_shape(arrs, "log_std.bias", (action_dim,))
        else:
            self._check_shape(arrs, "log_std", (noise_dim, action_dim if config.full_std else 1))

        low = self._as_float32("action_low", action_low)
        high = self._as_float32("action_high", action_high)
        for name, bound in (("action_low", low), ("action_high", high)):
            if bound.shape != (action_dim,):
                raise ValueError(f"{name} has shape {bound.shape}, expected ({action_dim},) from mu.weight.")
        if not (low < high).all():
            raise ValueError("action_low must be strictly below action_high in every dimension.")

        self._obs_dim = obs_dim
        self._action_dim = action_dim
        self._latent_dim = latent_dim
        self._noise_dim = noise_dim
        self._noise_from_obs = config.distribution == "sde_obs"
        self._arrays = arrs
        for frozen in arrs.values():
            frozen.flags.writeable = False
        self._activation = config.activation
        self._clip = config.clip_mean > 0.0
        self._clip_val = np.float32(config.clip_mean)
        self._weights_t = [
            np.ascontiguousarray(arrs[f"latent.{i}.weight"].T, dtype=np.float32) for i in range(n_hidden)
        ]
        self._biases = [arrs[f"latent.{i}.bias"].copy() for i in range(n_hidden)]
        self._mu_wt = np.ascontiguousarray(mu_w.T, dtype=np.float32)
        self._mu_b = arrs["mu.bias"].copy()
        if gaussian:
            self._log_std = np.zeros((0, 1), dtype=np.float32)
            self._ls_wt = np.ascontiguousarray(arrs["log_std.weight"].T, dtype=np.float32)
            self._ls_b = arrs["log_std.bias"].copy()
        else:
            self._log_std = arrs["log_std"].copy()
            self._ls_wt = np.zeros((latent_dim, 0), dtype=np.float32)
            self._ls_b = np.zeros(0, dtype=np.float32)
        self._low = low.copy()
        self._high = high.copy()
        self._range = (high - low).astype(np.float32)
        for frozen in (*self._weights_t, *self._biases, self._mu_wt, self._mu_b, self._log_std, self._ls_wt):
            frozen.flags.writeable = False
        for frozen in (self._low, self._high, self._range):
            frozen.flags.writeable = False
        self._bufs = [np.empty(n, dtype=np.float32) for n in config.net_arch]
        self._scratch = [np.empty(n, dtype=np.float32) for n in config.net_arch]
        self._mu_buf = np.empty(action_dim, dtype=np.float32)
        self._noise_buf = np.empty(action_dim, dtype=np.float32)

    @classmethod
    def from_arrays(
        cls,
        arrays: Mapping[str, np.ndarray],
        config: PolicyConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> SACActorPolicy:
        """Build a policy from exported arrays; ValueError naming the offending array on any mismatch.

        Every array must be a finite floating-point numpy array (cast to float32); shapes are
        checked against ``config.net_arch``, the observation dim (``latent.0.weight``'s columns) and
        the action dim (``mu.weight``'s rows).  ``action_low`` / ``action_high`` must be finite,
        of shape ``[action_dim]`` with ``low < high``.
        """
        return cls(arrays, config, action_low, action_high)

    @staticmethod
    def _as_float32(name: str, value: object) -> np.ndarray:
        return float32_array(name, value)

    @staticmethod
    def _check_shape(arrs: Mapping[str, np.ndarray], name: str, shape: tuple[int, ...]) -> None:
        if arrs[name].shape != shape:
            raise ValueError(f"{name} has shape {arrs[name].shape}, expected {shape}.")

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> PolicyConfig:
        """The structural config this policy was built with."""
        return self._config

    @property
    def obs_dim(self) -> int:
        """Observation size (input of the first layer)."""
        return self._obs_dim

    @property
    def action_dim(self) -> int:
        """Number of action dims."""
        return self._action_dim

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
    def arrays(self) -> Mapping[str, np.ndarray]:
        """The weights in torch layout, as given to :meth:`from_arrays` (read-only float32 arrays)."""
        return self._arrays

    @property
    def log_std(self) -> np.ndarray:
        """The (g)SDE ``log_std`` parameter (read-only float32, ``[noise_dim, action_dim or 1]``)."""
        self._require_sde("log_std")
        return self._log_std

    def _require_sde(self, what: str) -> None:
        if not self._noise_dim:
            raise ValueError(f"{what} exists only for the SDE distributions, not {self.distribution}.")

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
        """Std of the exploration matrix, ``[noise_dim, action_dim]`` (SB3's ``actor.get_std()``)."""
        self._require_sde("sigma")
        return sde_std(
            self._log_std,
            use_expln=self._config.use_expln,
            full_std=self._config.full_std,
            latent_dim=self._noise_dim,
            action_dim=self._action_dim,
        )

    def new_noise(self, seed: int) -> GSDENoise:
        """A :class:`GSDENoise` sized and configured for this policy, seeded with ``seed``."""
        self._require_sde("new_noise")
        return GSDENoise(
            self._log_std,
            use_expln=self._config.use_expln,
            full_std=self._config.full_std,
            latent_dim=self._noise_dim,
            action_dim=self._action_dim,
            seed=seed,
        )

    # ------------------------------------------------------------------ forward pass
    def _check_obs(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim not in (1, 2) or x.shape[-1] != self._obs_dim:
            raise ValueError(
                f"observation has shape {x.shape}, expected ({self._obs_dim},) or (batch, {self._obs_dim})."
            )
        if not np.isfinite(x).all():
            raise ValueError("observation contains NaN or inf.")
        return x

    def _check_theta(self, exploration_matrix: np.ndarray) -> np.ndarray:
        self._require_sde("an exploration matrix")
        theta = np.asarray(exploration_matrix, dtype=np.float32)
        if theta.shape != (self._noise_dim, self._action_dim):
            raise ValueError(
                f"exploration matrix has shape {theta.shape}, "
                f"expected ({self._noise_dim}, {self._action_dim})."
            )
        return theta

    def _latent_batch(self, x: np.ndarray) -> np.ndarray:
        h = x
        for wt, b in zip(self._weights_t, self._biases, strict=True):
            h = h @ wt
            h += b
            activate(self._activation, h, np.empty_like(h))
        return h

    def _latent_single(self, x: np.ndarray) -> np.ndarray:
        h = x
        for wt, b, buf, scratch in zip(self._weights_t, self._biases, self._bufs, self._scratch, strict=True):
            np.dot(h, wt, out=buf)
            buf += b
            activate(self._activation, buf, scratch)
            h = buf
        return h

    def _mean(self, latent: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        mu = latent @ self._mu_wt if out is None else np.dot(latent, self._mu_wt, out=out)
        mu += self._mu_b
        if self._clip:
            # Hardtanh; two ufuncs are much cheaper than np.clip's Python-level wrapper.
            np.maximum(mu, -self._clip_val, out=mu)
            np.minimum(mu, self._clip_val, out=mu)
        return mu

    def _squash_rescale(self, pre_tanh: np.ndarray) -> np.ndarray:
        np.tanh(pre_tanh, out=pre_tanh)
        action = pre_tanh + np.float32(1.0)
        action *= np.float32(0.5)
        action *= self._range
        action += self._low
        if not np.isfinite(action).all():
            raise ValueError("policy produced a non-finite action (non-finite exploration matrix?).")
        return action

    def latent(self, obs: np.ndarray) -> np.ndarray:
        """Last hidden layer of ``latent_pi`` for ``obs`` (``[obs_dim]`` -> ``[latent_dim]``, or batched)."""
        x = self._check_obs(obs)
        if x.ndim == 1:
            return self._latent_single(x).copy()
        return self._latent_batch(x) if self._weights_t else x.copy()

    def mean_actions(self, latent: np.ndarray) -> np.ndarray:
        """Pre-tanh mean ``mu`` from a latent (SB3's ``actor.mu``, Hardtanh-clipped when clip_mean > 0)."""
        lat = np.asarray(latent, dtype=np.float32)
        if lat.ndim not in (1, 2) or lat.shape[-1] != self._latent_dim:
            raise ValueError(
                f"latent has shape {lat.shape}, "
                f"expected ({self._latent_dim},) or (batch, {self._latent_dim})."
            )
        return self._mean(lat, None)

    def act(self, obs: np.ndarray, exploration_matrix: np.ndarray | None = None) -> np.ndarray:
        """Env-unit action for ``obs``: ``rescale(tanh(mu + latent @ theta))``, or ``rescale(tanh(mu))``.

        ``exploration_matrix`` is the current gSDE matrix ``theta`` (``[latent_dim, action_dim]``,
        e.g. :attr:`GSDENoise.exploration_matrix`); ``None`` gives the deterministic action.  A batch
        of observations uses the same matrix for every row, like SB3 with a single matrix.  Returns
        a new float32 array; ValueError on a wrongly shaped or non-finite input.
        """
        x = self._check_obs(obs)
        theta = None if exploration_matrix is None else self._check_theta(exploration_matrix)
        if x.ndim == 1:
            h = self._latent_single(x)
            mu = self._mean(h, self._mu_buf)
            if theta is not None:
                mu += np.dot(x if self._noise_from_obs else h, theta, out=self._noise_buf)
        else:
            h = self._latent_batch(x)
            mu = self._mean(h, None)
            if theta is not None:
                mu += (x if self._noise_from_obs else h) @ theta
        return self._squash_rescale(mu)

    def mean_std(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pre-tanh mean and state-dependent std of the unstructured (``squashed_gaussian``) actor.

        ``std = exp(clip(W_std latent + b_std, LOG_STD_MIN, LOG_STD_MAX))`` as SB3's ``use_sde=False``
        actor; new float32 arrays ``[action_dim]`` (or batched).
        """
        if self.distribution != "squashed_gaussian":
            raise ValueError(f"mean_std needs the squashed_gaussian distribution, not {self.distribution}.")
        x = self._check_obs(obs)
        h = self._latent_single(x).copy() if x.ndim == 1 else self._latent_batch(x)
        mu = self._mean(h, None)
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
