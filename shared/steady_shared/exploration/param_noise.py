"""Adaptive parameter-space noise, torch-free: the paper's "param noise" baseline.

Plappert et al. (2017), "Parameter Space Noise for Exploration", explore by adding Gaussian noise
``N(0, stddev^2)`` to the policy's weights (once per episode, or every few steps) instead of to its
actions.  Because the effect of a weight perturbation on the actions is hard to predict, ``stddev``
is adapted so that the perturbed policy's actions stay at a chosen distance from the unperturbed
ones: after each measurement ``d``,

    stddev <- stddev / alpha   if d > desired_action_stddev,
    stddev <- stddev * alpha   otherwise,

with the *adoption coefficient* ``alpha > 1`` (OpenAI baselines' ``AdaptiveParamNoiseSpec``, whose
defaults are ``0.1 / 0.1 / 1.01``; the paper's baseline uses ``sigma = 0.2``, this module's default).
The distance (:func:`action_distance`) is the root mean square difference between the two policies'
actions on the same batch of states, measured in the normalised ``[-1, 1]`` action space so that
``desired_action_stddev`` means the same thing whatever the robot's units.

:class:`AdaptiveParamNoise` holds the scale and a seeded generator; :meth:`~AdaptiveParamNoise.perturb`
works on any mapping of named float arrays, e.g. the arrays a ``SACActorPolicy`` is built from
(``latent.{i}.weight``, ``latent.{i}.bias``, ``mu.weight``, ``mu.bias``; baselines perturbs every
trainable actor parameter except layer-norm ones, and gSDE's ``log_std`` is not a policy weight).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

__all__ = ["AdaptiveParamNoise", "action_distance"]


def _check_positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a real number, got {value!r}.")
    out = float(value)
    if not math.isfinite(out) or out <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}.")
    return out


def _as_actions(name: str, value: np.ndarray) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}.")
    arr = arr.astype(np.float64)
    if arr.ndim not in (1, 2) or arr.size == 0:
        raise ValueError(
            f"{name} must be a non-empty [batch, action_dim] (or [action_dim]) array, got {arr.shape}."
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf.")
    return arr


def action_distance(
    a: np.ndarray, b: np.ndarray, *, low: np.ndarray | None = None, high: np.ndarray | None = None
) -> float:
    """Root mean square difference ``sqrt(mean((a - b)**2))`` over a batch of actions ``[batch, action_dim]``.

    ``a`` and ``b`` are the unperturbed and perturbed policy's actions for the same states (1-D
    ``[action_dim]`` is a batch of one).  The mean runs over the batch *and* the action dims, as in
    baselines' DDPG.  The actions are expected in the normalised ``[-1, 1]`` space (SB3's scaled
    actions, the ``tanh`` output before rescaling); pass the env's ``low`` and ``high`` to give
    actions in env units instead: they are first mapped to ``[-1, 1]`` by
    ``2 * (a - low) / (high - low) - 1``, which scales each dim's difference by ``2 / (high - low)``.
    Computed in float64.  Raises ValueError for mismatched shapes, non-finite values or bounds that
    are not finite with ``low < high`` of shape ``[action_dim]``.
    """
    x = _as_actions("a", a)
    y = _as_actions("b", b)
    if x.shape != y.shape:
        raise ValueError(f"a and b must have the same shape, got {x.shape} and {y.shape}.")
    diff = x - y
    if (low is None) != (high is None):
        raise ValueError("low and high must be given together (or neither, for actions already in [-1, 1]).")
    if low is not None and high is not None:
        lo = np.asarray(low, dtype=np.float64)
        hi = np.asarray(high, dtype=np.float64)
        dim = x.shape[-1]
        if lo.shape != (dim,) or hi.shape != (dim,):
            raise ValueError(f"low and high must have shape ({dim},), got {lo.shape} and {hi.shape}.")
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or not (lo < hi).all():
            raise ValueError("low and high must be finite with low < high in every action dim.")
        diff = diff * (2.0 / (hi - lo))
    return float(np.sqrt(np.mean(np.square(diff))))


class AdaptiveParamNoise:
    """Seeded adaptive Gaussian noise on policy weights: baselines' ``AdaptiveParamNoiseSpec`` plus the draws.

    ``current_stddev`` starts at ``initial_stddev``; :meth:`perturb` adds ``N(0, current_stddev^2)``
    to the named weight arrays; :meth:`adapt` moves ``current_stddev`` by a factor
    ``adoption_coefficient`` toward the value at which the measured :func:`action_distance` equals
    ``desired_action_stddev``.  In a loop where the distance grows with the scale the scale settles
    within a factor ``adoption_coefficient`` of that value and then oscillates around it.

    All draws come from ``np.random.default_rng(seed)`` in a fixed order (see :meth:`perturb`), so
    the perturbations are a deterministic function of the seed and of the sequence of calls.
    Raises ValueError naming the field for a non-positive or non-finite ``initial_stddev`` or
    ``desired_action_stddev``, an ``adoption_coefficient`` that is not above 1, or a ``seed`` that
    is not a non-negative integer.
    """

    __slots__ = ("_adoption_coefficient", "_current_stddev", "_desired", "_initial", "_rng")

    def __init__(
        self,
        *,
        initial_stddev: float = 0.2,
        desired_action_stddev: float = 0.2,
        adoption_coefficient: float = 1.01,
        seed: int,
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}.")
        self._initial = _check_positive("initial_stddev", initial_stddev)
        self._desired = _check_positive("desired_action_stddev", desired_action_stddev)
        coef = _check_positive("adoption_coefficient", adoption_coefficient)
        if coef <= 1:
            raise ValueError(
                "adoption_coefficient must be above 1 (the factor the scale moves by), "
                f"got {adoption_coefficient!r}."
            )
        self._adoption_coefficient = coef
        self._current_stddev = self._initial
        self._rng = np.random.default_rng(int(seed))

    def perturb(self, arrays: Mapping[str, np.ndarray], names: Iterable[str]) -> dict[str, np.ndarray]:
        """Return a copy of ``arrays`` whose arrays named in ``names`` carry ``N(0, current_stddev^2)`` noise.

        Each named array becomes a new float32 array ``array + current_stddev * standard_normal``
        (noise drawn in float32); the other entries are passed through as the very same objects,
        untouched, and the input mapping and arrays are never modified.  Noise is drawn in the
        order of ``arrays``'s keys (not of ``names``, which may be a set), so the result depends
        only on the seed, the call sequence and the arrays.  Raises ValueError for a name that is
        not in ``arrays`` (listing the available ones), a non-floating or non-finite named array, or
        ``names`` given as a single string.
        """
        if not isinstance(arrays, Mapping):
            raise ValueError(f"arrays must be a mapping of name to array, got {type(arrays).__name__}.")
        if isinstance(names, str):
            raise ValueError(f"names must be an iterable of array names, not the string {names!r}.")
        wanted = set(names)
        unknown = sorted(str(n) for n in wanted if n not in arrays)
        if unknown:
            raise ValueError(
                f"unknown array name(s) {', '.join(unknown)}; available: {', '.join(map(str, arrays))}."
            )
        scale = np.float32(self._current_stddev)
        out: dict[str, np.ndarray] = {}
        for key, value in arrays.items():
            if key not in wanted:
                out[key] = value
                continue
            if not isinstance(value, np.ndarray) or not np.issubdtype(value.dtype, np.floating):
                kind = value.dtype if isinstance(value, np.ndarray) else type(value).__name__
                raise ValueError(f"{key} must be a floating-point numpy array, got {kind}.")
            base = value.astype(np.float32)  # always a copy: the input is never written
            if not np.isfinite(base).all():
                raise ValueError(f"{key} contains NaN or inf (or values beyond float32 range).")
            noise = self._rng.standard_normal(base.shape, dtype=np.float32)
            noise *= scale
            base += noise
            out[key] = base
        return out

    def adapt(self, distance: float) -> float:
        """Update the scale from a measured :func:`action_distance` and return the new ``current_stddev``.

        ``distance > desired_action_stddev`` divides the scale by ``adoption_coefficient``, anything
        else (equality included, as in baselines) multiplies it.  Raises ValueError for a negative
        or non-finite distance.
        """
        if isinstance(distance, bool) or not isinstance(distance, int | float | np.integer | np.floating):
            raise ValueError(f"distance must be a real number, got {distance!r}.")
        d = float(distance)
        if not math.isfinite(d) or d < 0:
            raise ValueError(f"distance must be a non-negative finite number, got {distance!r}.")
        if d > self._desired:
            self._current_stddev /= self._adoption_coefficient
        else:
            self._current_stddev *= self._adoption_coefficient
        return self._current_stddev

    def reset(self) -> None:
        """Put ``current_stddev`` back to ``initial_stddev`` (the generator is not reseeded)."""
        self._current_stddev = self._initial

    @property
    def current_stddev(self) -> float:
        """The std of the weight noise :meth:`perturb` adds now."""
        return self._current_stddev

    @property
    def initial_stddev(self) -> float:
        """The starting std."""
        return self._initial

    @property
    def desired_action_stddev(self) -> float:
        """The target :func:`action_distance` between perturbed and unperturbed actions."""
        return self._desired

    @property
    def adoption_coefficient(self) -> float:
        """The factor the std is multiplied or divided by at each :meth:`adapt`."""
        return self._adoption_coefficient

    def __repr__(self) -> str:
        return (
            f"AdaptiveParamNoise(current_stddev={self._current_stddev}, "
            f"desired_action_stddev={self._desired}, adoption_coefficient={self._adoption_coefficient})"
        )
