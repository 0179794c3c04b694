"""What the two numpy policies share (torch-free): loading SB3's exported arrays, the MLP forward pass
in float32, the activations, the gSDE pieces and the action bounds.

:class:`NumpyPolicy` is the base of :class:`~steady_shared.policies.sac_actor.SACActorPolicy` (SAC's
actor) and :class:`~steady_shared.policies.actor_critic.ActorCriticPolicy` (PPO / A2C). Both receive
torch-layout arrays (``<net>.{i}.weight`` ``[out, in]``, ``<net>.{i}.bias`` ``[out]``, ``mu.weight``
``[action_dim, latent_dim]``, ``mu.bias``, ``log_std``) with the env's action bounds, check every name,
dtype and shape against their config (ValueError naming the offending array), and keep the weights
transposed once into contiguous float32 ``[in, out]`` matrices for the forward pass. Each subclass
declares its array names and its heads; everything else is here.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields
from typing import Any, ClassVar, Generic, Protocol, Self, TypeVar

import numpy as np

from steady_shared.exploration.gsde import GSDENoise, sde_std
from steady_shared.finite import all_finite
from steady_shared.policies.layer import Layer
from steady_shared.policies.single_step import OBS_NOT_FINITE, SingleStep

__all__ = [
    "SUPPORTED_ACTIVATIONS",
    "NumpyPolicy",
    "PolicyConfigBase",
    "activate",
    "activation",
    "check_activation",
    "check_bools",
    "check_shape",
    "config_entries",
    "float32_array",
    "layer_sizes",
]

#: Activation names the policy configs accept, matching the torch modules of the same role:
#: ``nn.ReLU``, ``nn.Tanh``, ``nn.ELU`` (alpha=1), ``nn.LeakyReLU`` (negative_slope=0.01),
#: ``nn.SiLU`` and ``nn.GELU`` (exact erf form, ``approximate="none"``).
SUPPORTED_ACTIVATIONS: tuple[str, ...] = ("relu", "tanh", "elu", "leaky_relu", "silu", "gelu")

_SQRT_HALF = math.sqrt(0.5)
_ERF = np.frompyfunc(math.erf, 1, 1)
# exp(-x) for x below this would overflow float32; SiLU is ~0 there anyway (x * e^x < 1e-33).
_SILU_EXP_CAP = np.float32(80.0)
_LEAKY_SLOPE = np.float32(0.01)
_FLOAT32 = np.dtype(np.float32)
"""numpy's float32 dtype, one object: ``x.dtype is _FLOAT32`` is the cheapest dtype test."""
_ZERO = np.zeros((), dtype=np.float32)
"""0 as a 0-d array: numpy converts a Python scalar operand at every call (1.1 us against 0.7 us for
``maximum`` on 300 elements), and the float32 result is the same."""


def float32_array(name: str, value: object) -> np.ndarray:
    """A float32 copy of a finite floating-point numpy array; ValueError naming ``name`` otherwise."""
    if not isinstance(value, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(value).__name__}.")
    if value.dtype.kind != "f":  # np.issubdtype(dtype, np.floating), at a tenth of its cost
        raise ValueError(f"{name} must be a floating-point array, got dtype {value.dtype}.")
    arr = value.astype(np.float32)
    if not all_finite(arr):
        raise ValueError(f"{name} contains NaN or inf (or values beyond float32 range).")
    return arr


def _relu(x: np.ndarray, scratch: np.ndarray) -> None:
    np.maximum(x, _ZERO, out=x)


def _tanh(x: np.ndarray, scratch: np.ndarray) -> None:
    np.tanh(x, out=x)


def _elu(x: np.ndarray, scratch: np.ndarray) -> None:
    np.minimum(x, _ZERO, out=scratch)
    np.expm1(scratch, out=scratch)
    np.maximum(x, _ZERO, out=x)
    x += scratch


def _leaky_relu(x: np.ndarray, scratch: np.ndarray) -> None:
    np.minimum(x, _ZERO, out=scratch)
    scratch *= _LEAKY_SLOPE
    np.maximum(x, _ZERO, out=x)
    x += scratch


def _silu(x: np.ndarray, scratch: np.ndarray) -> None:
    np.negative(x, out=scratch)
    np.minimum(scratch, _SILU_EXP_CAP, out=scratch)
    np.exp(scratch, out=scratch)
    scratch += 1.0
    np.divide(x, scratch, out=x)


def _gelu(x: np.ndarray, scratch: np.ndarray) -> None:
    # numpy has no vectorised erf: math.erf per element (double precision, then float32).
    erf = np.asarray(_ERF(x.astype(np.float64) * _SQRT_HALF), dtype=np.float64)
    x *= (0.5 * (1.0 + erf)).astype(np.float32)


_ACTIVATIONS: dict[str, Callable[[np.ndarray, np.ndarray], None]] = {
    "relu": _relu,
    "tanh": _tanh,
    "elu": _elu,
    "leaky_relu": _leaky_relu,
    "silu": _silu,
    "gelu": _gelu,
}
assert tuple(_ACTIVATIONS) == SUPPORTED_ACTIVATIONS


def activation(name: str) -> Callable[[np.ndarray, np.ndarray], None]:
    """The in-place activation ``name`` as ``f(x, scratch)`` (``scratch``: a workspace shaped like
    ``x``); a policy looks it up once, not at every layer of every step.

    Every formula reproduces torch's float32 result to ~1 ulp: ELU via ``expm1`` and LeakyReLU via
    ``x * 0.01`` on the negative side, each branch computed exactly (``max(x,0) + f(min(x,0))``).
    """
    try:
        return _ACTIVATIONS[name]
    except KeyError:  # the configs validate the name first
        raise ValueError(f"unsupported activation {name!r}") from None


def activate(name: str, x: np.ndarray, scratch: np.ndarray) -> None:
    """Apply activation ``name`` to ``x`` in place (see :func:`activation`)."""
    activation(name)(x, scratch)


# ---------------------------------------------------------------------- config validation
def check_activation(value: object) -> None:
    """ValueError unless ``value`` is one of :data:`SUPPORTED_ACTIVATIONS`."""
    if not isinstance(value, str) or value not in SUPPORTED_ACTIVATIONS:
        raise ValueError(f"activation must be one of {', '.join(SUPPORTED_ACTIVATIONS)}; got {value!r}.")


def layer_sizes(name: str, value: object) -> tuple[int, ...]:
    """Hidden layer sizes as a tuple of ints from any sequence of positive ints; ValueError naming
    ``name`` otherwise."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"{name} must be a list of positive layer sizes; got {value!r}.")
    sizes = list(value)
    for size in sizes:
        if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
            raise ValueError(f"{name} must contain positive integers; got {size!r} in {sizes!r}.")
    return tuple(int(s) for s in sizes)


def check_bools(config: object, names: Sequence[str]) -> None:
    """Check that each field ``names`` of a frozen dataclass is a bool (numpy's included) and store it
    as a Python bool; ValueError naming the first field that is not."""
    for name in names:
        value = getattr(config, name)
        if not isinstance(value, bool | np.bool_):
            raise ValueError(f"{name} must be a bool; got {value!r}.")
        object.__setattr__(config, name, bool(value))


def check_shape(arrs: Mapping[str, np.ndarray], name: str, shape: tuple[int, ...]) -> None:
    """ValueError naming array ``name`` unless its shape is ``shape``."""
    if arrs[name].shape != shape:
        raise ValueError(f"{name} has shape {arrs[name].shape}, expected {shape}.")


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


class PolicyConfigBase:
    """The plain-mapping form of a policy config, a frozen dataclass whose fields are all required on
    the wire: :meth:`to_dict` (layer-size tuples as lists) and its inverse :meth:`from_dict`."""

    #: What :meth:`from_dict`'s errors call the mapping ("policy config").
    _WHAT: ClassVar[str]
    __dataclass_fields__: ClassVar[dict[str, Any]]  # set by @dataclass on the subclass

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/msgpack-friendly form; :meth:`from_dict` inverts it."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Self:
        """Build a config from :meth:`to_dict`'s output; ValueError on missing, unknown or bad keys."""
        keys = tuple(f.name for f in fields(cls))
        return cls(**config_entries(d, keys, cls._WHAT))


# ---------------------------------------------------------------------- the policy base
class _Config(Protocol):
    @property
    def activation(self) -> str: ...

    @property
    def use_expln(self) -> bool: ...

    @property
    def full_std(self) -> bool: ...


ConfigT = TypeVar("ConfigT", bound=_Config)


class NumpyPolicy(ABC, Generic[ConfigT]):
    """An SB3 policy network loaded from exported arrays and evaluated with numpy in float32.

    A subclass names its config type and arrays (:meth:`_expected_names`), checks its hidden nets
    (:meth:`_check_nets`, returning the size of the latent the action head ``mu`` reads) and its other
    heads (:meth:`_check_heads`, which also sets ``_noise_dim`` and ``_log_std``, the rows and the
    parameter of the gSDE exploration matrix), and says when it has gSDE (:meth:`_require_sde`).
    Build one with :meth:`from_arrays`. An instance is not thread-safe (subclasses may reuse buffers).
    """

    #: The config class the policy accepts, and how its error names it ("a PolicyConfig").
    _CONFIG: ClassVar[type]
    _CONFIG_NAME: ClassVar[str]
    #: How errors call the arrays ("policy", "actor-critic").
    _ARRAYS_NAME: ClassVar[str]
    #: The net whose first layer gives the observation size, and how errors call its last layer.
    _FIRST_NET: ClassVar[str]
    _LATENT_NAME: ClassVar[str]

    _noise_dim: int
    _log_std: np.ndarray
    _step: SingleStep
    """The control step for one observation (each subclass builds it from its actor network)."""

    def __init__(
        self,
        arrays: Mapping[str, np.ndarray],
        config: ConfigT,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> None:
        """Validate and load the arrays; prefer the equivalent :meth:`from_arrays`."""
        if not isinstance(config, self._CONFIG):
            raise ValueError(f"config must be {self._CONFIG_NAME}, got {type(config).__name__}.")
        if not isinstance(arrays, Mapping):
            raise ValueError(f"arrays must be a mapping of name to array, got {type(arrays).__name__}.")
        expected = self._expected_names(config)
        missing = [k for k in expected if k not in arrays]
        if missing:
            raise ValueError(f"missing {self._ARRAYS_NAME} array(s): {', '.join(missing)}.")
        unknown = sorted(str(k) for k in arrays if k not in expected)
        if unknown:
            raise ValueError(
                f"unexpected {self._ARRAYS_NAME} array(s) {', '.join(unknown)} "
                f"for {self._architecture(config)}."
            )
        arrs = {k: float32_array(k, arrays[k]) for k in expected}

        mu_w = arrs["mu.weight"]
        if mu_w.ndim != 2 or mu_w.shape[0] < 1 or mu_w.shape[1] < 1:
            raise ValueError(
                f"mu.weight must be a non-empty 2-D [action_dim, {self._LATENT_NAME}] array, "
                f"got {mu_w.shape}."
            )
        action_dim = int(mu_w.shape[0])
        first = f"{self._FIRST_NET}.0.weight"
        if first in arrs:
            w0 = arrs[first]
            if w0.ndim != 2 or w0.shape[1] < 1:
                raise ValueError(f"{first} must be a 2-D [out, obs_dim] array, got shape {w0.shape}.")
            obs_dim = int(w0.shape[1])
        else:
            obs_dim = int(mu_w.shape[1])
        latent_dim = self._check_nets(arrs, config, obs_dim)
        check_shape(arrs, "mu.weight", (action_dim, latent_dim))
        check_shape(arrs, "mu.bias", (action_dim,))
        self._check_heads(arrs, config, obs_dim, latent_dim, action_dim)

        low = float32_array("action_low", action_low)
        high = float32_array("action_high", action_high)
        for name, bound in (("action_low", low), ("action_high", high)):
            if bound.shape != (action_dim,):
                raise ValueError(f"{name} has shape {bound.shape}, expected ({action_dim},) from mu.weight.")
        if not (low < high).all():
            raise ValueError("action_low must be strictly below action_high in every dimension.")

        self._config = config
        self._activation = activation(config.activation)
        self._arrays = arrs
        self._obs_dim = obs_dim
        self._obs_shape = (obs_dim,)
        self._action_dim = action_dim
        self._latent_dim = latent_dim
        self._low = low
        self._high = high
        self._range = (high - low).astype(np.float32)
        self._half_range = (np.float32(0.5) * self._range).astype(np.float32)
        """0.5 * (high - low), exact (a power-of-two scale): the rescale's two products in one."""
        self._ones = np.ones(action_dim, dtype=np.float32)
        self._unit_bounds = bool((low == -1.0).all() and (high == 1.0).all())
        """Whether the action space is [-1, 1] (what SB3 recommends): the rescale is then the
        identity."""
        self._mu = Layer.of(mu_w, arrs["mu.bias"])
        self._mu_wt = self._mu.wt
        self._mu_b = self._mu.b
        self._clip_val: np.float32 | None = None  # a Hardtanh bound on the mean (SAC's clip_mean)
        self._clip_bounds: tuple[np.ndarray, np.ndarray] | None = None  # (-clip, clip) per action
        self._sigma = (
            sde_std(
                self._log_std,
                use_expln=config.use_expln,
                full_std=config.full_std,
                latent_dim=self._noise_dim,
                action_dim=action_dim,
            )
            if self._noise_dim
            else np.zeros((0, action_dim), dtype=np.float32)
        )
        for frozen in (
            *arrs.values(),
            low,
            high,
            self._range,
            self._half_range,
            self._ones,
            self._sigma,
        ):
            frozen.flags.writeable = False

    # ------------------------------------------------------------------ what a subclass declares
    @abstractmethod
    def _expected_names(self, config: ConfigT) -> list[str]:
        """Every array name the config calls for, in loading order."""

    @abstractmethod
    def _architecture(self, config: ConfigT) -> str:
        """The config's layer sizes, for the error on unexpected arrays ("net_arch [64, 64]")."""

    @abstractmethod
    def _check_nets(self, arrs: Mapping[str, np.ndarray], config: ConfigT, obs_dim: int) -> int:
        """Check the hidden nets' shapes; the size of the latent ``mu`` reads."""

    @abstractmethod
    def _check_heads(
        self, arrs: Mapping[str, np.ndarray], config: ConfigT, obs_dim: int, latent_dim: int, action_dim: int
    ) -> None:
        """Check the heads other than ``mu``; set ``_noise_dim`` (0 without gSDE) and ``_log_std``."""

    @abstractmethod
    def _require_sde(self, what: str) -> None:
        """ValueError naming ``what`` when the policy has no gSDE exploration matrix."""

    @staticmethod
    def _check_net(arrs: Mapping[str, np.ndarray], prefix: str, sizes: Sequence[int], in_dim: int) -> int:
        """Check ``prefix.{i}.weight`` / ``.bias`` against ``sizes`` from ``in_dim``; the last size."""
        for i, out_dim in enumerate(sizes):
            check_shape(arrs, f"{prefix}.{i}.weight", (out_dim, in_dim))
            check_shape(arrs, f"{prefix}.{i}.bias", (out_dim,))
            in_dim = out_dim
        return in_dim

    def _layers(self, prefix: str, n: int) -> list[Layer]:
        """The hidden layers ``prefix.0`` to ``prefix.{n-1}`` (see :class:`Layer`)."""
        return [
            Layer.of(self._arrays[f"{prefix}.{i}.weight"], self._arrays[f"{prefix}.{i}.bias"])
            for i in range(n)
        ]

    @classmethod
    def from_arrays(
        cls,
        arrays: Mapping[str, np.ndarray],
        config: ConfigT,
        action_low: np.ndarray,
        action_high: np.ndarray,
    ) -> Self:
        """Build a policy from exported arrays; ValueError naming the offending array on any mismatch.

        Every array must be a finite floating-point numpy array (cast to float32), shaped as the
        class docstring says for ``config``: the observation dim is the first layer's columns, the
        action dim ``mu.weight``'s rows. ``action_low`` / ``action_high`` must be finite, of shape
        ``[action_dim]`` with ``low < high``.
        """
        return cls(arrays, config, action_low, action_high)

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> ConfigT:
        """The structural config this policy was built with."""
        return self._config

    @property
    def arrays(self) -> Mapping[str, np.ndarray]:
        """The weights in torch layout, as given to :meth:`from_arrays` (read-only float32 arrays)."""
        return self._arrays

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
        """Size of the policy latent ``mu`` reads: the last hidden layer, ``obs_dim`` for an empty net."""
        return self._latent_dim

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
        """Std of the gSDE exploration matrix, ``[noise_dim, action_dim]`` (SB3's ``get_std()``),
        read-only float32."""
        self._require_sde("sigma")
        return self._sigma

    def new_noise(self, seed: int) -> GSDENoise:
        """A :class:`~steady_shared.exploration.gsde.GSDENoise` sized and configured for this policy,
        seeded with ``seed``."""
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
    def _check_obs(self, obs: np.ndarray, *, single_checked_later: bool = False) -> np.ndarray:
        """``obs`` as float32 ``[obs_dim]`` or ``[batch, obs_dim]``; ValueError if shaped otherwise or
        not finite. With ``single_checked_later`` a single observation's finiteness is left to the
        caller (:meth:`SingleStep.latent <steady_shared.policies.single_step.SingleStep.latent>`
        checks it for nothing)."""
        if type(obs) is np.ndarray and obs.dtype is _FLOAT32 and obs.shape == self._obs_shape:
            x = obs  # a control step's observation: the checks below in one comparison
        else:
            x = np.asarray(obs, dtype=np.float32)
            if x.ndim not in (1, 2) or x.shape[-1] != self._obs_dim:
                raise ValueError(
                    f"observation has shape {x.shape}, "
                    f"expected ({self._obs_dim},) or (batch, {self._obs_dim})."
                )
        if not (single_checked_later and x.ndim == 1) and not all_finite(x):
            raise ValueError(OBS_NOT_FINITE)
        return x

    def _check_theta(self, exploration_matrix: np.ndarray, *, finite: bool = False) -> np.ndarray:
        """The exploration matrix as float32 ``[noise_dim, action_dim]``; ValueError if shaped otherwise
        (or, with ``finite``, not finite) or the policy has no gSDE. The matrix held by the single
        step's head passed these checks when it entered, so it is returned as it is."""
        self._require_sde("an exploration matrix")
        if exploration_matrix is self._step.theta:
            return exploration_matrix
        theta = np.asarray(exploration_matrix, dtype=np.float32)
        if theta.shape != (self._noise_dim, self._action_dim):
            raise ValueError(
                f"exploration matrix has shape {theta.shape}, "
                f"expected ({self._noise_dim}, {self._action_dim})."
            )
        if finite and not all_finite(theta):
            raise ValueError("exploration matrix contains NaN or inf.")
        return theta

    def _mlp(self, x: np.ndarray, layers: Sequence[Layer]) -> np.ndarray:
        """``act(W_k ... act(W_0 x + b_0) ... + b_k)`` (a new array; ``x`` itself for no layer)."""
        h = x
        for wt, b, _ in layers:
            h = h @ wt
            h += b
            self._activation(h, np.empty_like(h))
        return h

    def _mean(self, latent: np.ndarray) -> np.ndarray:
        """``mu = W_mu latent + b_mu`` (a new array), Hardtanh-clipped when the policy has a bound."""
        mu: np.ndarray = latent @ self._mu_wt
        mu += self._mu_b
        return self._hardtanh(mu)

    def _hardtanh(self, mu: np.ndarray) -> np.ndarray:
        """``mu`` clipped in place to the policy's bound on the mean, when it has one (SAC's
        ``clip_mean``); ``mu`` itself."""
        if self._clip_val is not None:
            # two ufuncs are much cheaper than np.clip's Python-level wrapper, and array operands
            # cheaper than a scalar numpy converts at every call
            if self._clip_bounds is None:
                bound = np.full(self._action_dim, self._clip_val, dtype=np.float32)
                self._clip_bounds = (-bound, bound)
            np.maximum(mu, self._clip_bounds[0], out=mu)
            np.minimum(mu, self._clip_bounds[1], out=mu)
        return mu

    def _rescale(self, squashed: np.ndarray) -> np.ndarray:
        """``low + 0.5 * (a + 1) * (high - low)`` for ``a`` in ``[-1, 1]`` (SB3's ``unscale_action``);
        a new float32 array. For a [-1, 1] action space that is ``a`` itself (a copy): SB3 computes
        ``(a + 1) - 1``, which differs from ``a`` by the rounding of ``a + 1`` (at most 6e-8)."""
        if self._unit_bounds:
            return squashed.copy()
        # SB3's order; 0.5 * (a + 1) * range == (a + 1) * (0.5 * range) exactly (scaling by 0.5 is
        # exact), so one product less gives the same float32 action
        action: np.ndarray = np.add(squashed, self._ones)
        action *= self._half_range
        action += self._low
        return action
