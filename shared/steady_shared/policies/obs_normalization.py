"""Observation normalization as stable-baselines3's ``VecNormalize`` computes it (numpy, torch-free).

* :class:`RunningMeanStd` is SB3's ``stable_baselines3.common.running_mean_std.RunningMeanStd``:
  the same parallel (Chan et al.) update, float64 statistics, a pseudo-count of ``1e-4`` to start.
* :class:`ObsNormalizer` is the frozen normalizer an actor applies: SB3's
  ``VecNormalize.normalize_obs``, ``clip((obs - mean) / sqrt(var + epsilon), -clip, clip)``
  computed in float64 (SB3's statistics are float64) and returned as float32.
* The learner ships a normalizer inside ``PolicyWeights``: arrays :data:`MEAN` and :data:`VAR`
  (float32 ``[obs_dim]``) and config keys :data:`CLIP` and :data:`EPSILON`.
  :func:`to_weights` adds them, :func:`split_normalization` takes them out again (validated) and
  leaves the policy's own arrays and config, which the policy classes accept as they are.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from steady_shared.policies.base import float32_array

__all__ = [
    "ARRAY_KEYS",
    "CLIP",
    "CONFIG_KEYS",
    "EPSILON",
    "MEAN",
    "VAR",
    "ObsNormalizer",
    "RunningMeanStd",
    "split_normalization",
    "to_weights",
]

MEAN = "obs_rms.mean"
VAR = "obs_rms.var"
CLIP = "norm_obs_clip"
EPSILON = "norm_epsilon"
ARRAY_KEYS: tuple[str, ...] = (MEAN, VAR)
CONFIG_KEYS: tuple[str, ...] = (CLIP, EPSILON)


class RunningMeanStd:
    """Running mean and variance of a data stream, exactly SB3's ``RunningMeanStd``.

    ``update(arr)`` adds the rows of ``arr`` (``[batch, *shape]``) as one batch; combining batches
    is exact in real arithmetic, so the result does not depend on how the data was split into
    batches (only float rounding does).
    """

    def __init__(self, epsilon: float = 1e-4, shape: tuple[int, ...] = ()) -> None:
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = epsilon

    def copy(self) -> RunningMeanStd:
        """An independent copy."""
        new = RunningMeanStd(shape=self.mean.shape)
        new.mean = self.mean.copy()
        new.var = self.var.copy()
        new.count = float(self.count)
        return new

    def combine(self, other: RunningMeanStd) -> None:
        """Add the statistics of ``other``."""
        self.update_from_moments(other.mean, other.var, other.count)

    def update(self, arr: np.ndarray) -> None:
        """Add the rows of ``arr`` (one batch)."""
        batch_mean = np.mean(arr, axis=0)
        batch_var = np.var(arr, axis=0)
        batch_count = arr.shape[0]
        self.update_from_moments(batch_mean, batch_var, batch_count)

    def update_from_moments(self, batch_mean: np.ndarray, batch_var: np.ndarray, batch_count: float) -> None:
        """Add a batch given by its mean, (population) variance and size; SB3's formula term by term."""
        delta = batch_mean - self.mean
        tot_count = self.count + batch_count

        new_mean = self.mean + delta * batch_count / tot_count
        m_a = self.var * self.count
        m_b = batch_var * batch_count
        m_2 = m_a + m_b + np.square(delta) * self.count * batch_count / (self.count + batch_count)
        new_var = m_2 / (self.count + batch_count)

        self.mean = new_mean
        self.var = new_var
        self.count = batch_count + self.count


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _positive(name: str, value: object) -> float:
    if (
        isinstance(value, bool | np.bool_)
        or not isinstance(value, int | float | np.integer | np.floating)
        or not 0 < float(value) <= _FLOAT32_MAX
    ):
        raise ValueError(
            f"{name} must be a number > 0 and <= {_FLOAT32_MAX:.8g} (float32's largest); got {value!r}."
        )
    return float(value)


@dataclass(frozen=True, eq=False)
class ObsNormalizer:
    """Frozen observation statistics and ``VecNormalize.normalize_obs`` with them.

    ``mean`` and ``var`` are float32 ``[obs_dim]`` (what the wire carries; read-only copies),
    ``clip`` is ``clip_obs`` and ``epsilon`` SB3's ``epsilon``. Construction validates every field
    (ValueError naming it): finite float32 values, ``var >= 0``, equal 1-D shapes, ``clip`` and
    ``epsilon`` in ``(0, float32 max]`` (so a finite observation never normalizes to infinity).
    """

    mean: np.ndarray
    var: np.ndarray
    clip: float
    epsilon: float
    _mean64: np.ndarray = field(init=False, repr=False)
    _scale64: np.ndarray = field(init=False, repr=False)
    _bounds64: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        mean = float32_array(MEAN, self.mean)
        var = float32_array(VAR, self.var)
        if mean.ndim != 1 or mean.shape[0] < 1:
            raise ValueError(f"{MEAN} must be a non-empty 1-D [obs_dim] array, got shape {mean.shape}.")
        if var.shape != mean.shape:
            raise ValueError(f"{VAR} has shape {var.shape}, expected {mean.shape} like {MEAN}.")
        if (var < 0).any():
            raise ValueError(f"{VAR} must be >= 0 everywhere; got minimum {float(var.min())!r}.")
        mean.flags.writeable = False
        var.flags.writeable = False
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "var", var)
        object.__setattr__(self, "clip", _positive(CLIP, self.clip))
        object.__setattr__(self, "epsilon", _positive(EPSILON, self.epsilon))
        # float64 like SB3's statistics; sqrt(var + eps) once, the same value SB3 computes per call.
        object.__setattr__(self, "_mean64", mean.astype(np.float64))
        object.__setattr__(self, "_scale64", np.sqrt(var.astype(np.float64) + self.epsilon))
        # 0-d operands: numpy converts a Python float at every call
        object.__setattr__(self, "_bounds64", (np.array(-self.clip), np.array(self.clip)))

    @classmethod
    def from_rms(cls, rms: RunningMeanStd, clip: float, epsilon: float) -> ObsNormalizer:
        """Freeze ``rms`` as the wire carries it (float32-rounded mean and var)."""
        return cls(np.asarray(rms.mean), np.asarray(rms.var), clip, epsilon)

    @property
    def obs_dim(self) -> int:
        """Observation size."""
        return int(self.mean.shape[0])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Normalize ``[obs_dim]`` or ``[batch, obs_dim]`` observations (float32 result).

        Non-finite inputs are not checked here: NaN stays NaN, infinities clip to ``+-clip``.
        """
        arr = np.asarray(obs)
        if arr.ndim not in (1, 2) or arr.shape[-1] != self.obs_dim:
            raise ValueError(
                f"observation has shape {arr.shape}, expected ({self.obs_dim},) or (batch, {self.obs_dim})."
            )
        # np.clip's result (NaN stays NaN) from two ufuncs: its Python wrapper cost more than the math
        x: np.ndarray = np.subtract(arr, self._mean64)
        x /= self._scale64
        np.maximum(x, self._bounds64[0], out=x)
        np.minimum(x, self._bounds64[1], out=x)
        return x.astype(np.float32)

    def arrays(self) -> dict[str, np.ndarray]:
        """The wire arrays (float32 copies)."""
        return {MEAN: self.mean.copy(), VAR: self.var.copy()}

    def config(self) -> dict[str, float]:
        """The wire config entries."""
        return {CLIP: self.clip, EPSILON: self.epsilon}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ObsNormalizer):
            return NotImplemented
        return (
            np.array_equal(self.mean, other.mean)
            and np.array_equal(self.var, other.var)
            and self.clip == other.clip
            and self.epsilon == other.epsilon
        )

    __hash__ = None  # type: ignore[assignment]


def to_weights(
    arrays: Mapping[str, np.ndarray], config: Mapping[str, Any], normalizer: ObsNormalizer | None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The policy's arrays and config with ``normalizer`` added (unchanged copies when None).

    ValueError when the policy already uses one of the normalization names.
    """
    out_arrays = dict(arrays)
    out_config = dict(config)
    if normalizer is None:
        return out_arrays, out_config
    taken = [k for k in ARRAY_KEYS if k in out_arrays] + [k for k in CONFIG_KEYS if k in out_config]
    if taken:
        raise ValueError(f"policy weights already hold normalization key(s): {', '.join(taken)}.")
    out_arrays.update(normalizer.arrays())
    out_config.update(normalizer.config())
    return out_arrays, out_config


def split_normalization(
    arrays: Mapping[str, np.ndarray], config: Mapping[str, Any], obs_dim: int | None = None
) -> tuple[ObsNormalizer | None, dict[str, np.ndarray], dict[str, Any]]:
    """Take the normalizer out of received weights: ``(normalizer or None, policy arrays, policy config)``.

    No normalization keys at all means no observation normalization. Some but not all of them, or
    invalid values (see :class:`ObsNormalizer`), or a size other than ``obs_dim`` (when given) is a
    ValueError naming the field.
    """
    if not isinstance(arrays, Mapping):
        raise ValueError(f"weights arrays must be a mapping, got {type(arrays).__name__}.")
    if not isinstance(config, Mapping):
        raise ValueError(f"weights config must be a mapping, got {type(config).__name__}.")
    present = [k for k in ARRAY_KEYS if k in arrays] + [k for k in CONFIG_KEYS if k in config]
    policy_arrays = {k: v for k, v in arrays.items() if k not in ARRAY_KEYS}
    policy_config = {k: v for k, v in config.items() if k not in CONFIG_KEYS}
    if not present:
        return None, policy_arrays, policy_config
    missing = [k for k in ARRAY_KEYS if k not in arrays] + [k for k in CONFIG_KEYS if k not in config]
    if missing:
        raise ValueError(
            f"observation normalization is incomplete: has {', '.join(present)} "
            f"but lacks {', '.join(missing)}."
        )
    normalizer = ObsNormalizer(arrays[MEAN], arrays[VAR], config[CLIP], config[EPSILON])
    if obs_dim is not None and normalizer.obs_dim != obs_dim:
        raise ValueError(f"{MEAN} has {normalizer.obs_dim} entries, expected obs_dim {obs_dim}.")
    return normalizer, policy_arrays, policy_config
