"""Generalized State-Dependent Exploration (gSDE) math, torch-free.

gSDE perturbs the pre-squash mean of the policy with ``latent @ theta`` where ``latent`` is the
last hidden layer of the actor and ``theta`` is an *exploration matrix* drawn from
``N(0, sigma^2)`` element-wise.  The matrix is redrawn every ``n`` steps (or once per episode),
which keeps the noise a deterministic function of the state in between draws and makes the
resulting actions smooth.

Everything here mirrors stable-baselines3's ``StateDependentNoiseDistribution`` so that an actor
running this module explores exactly like the learner's SB3 policy would:

* :func:`sde_std` is SB3's ``get_std`` (``exp`` or ``expln``, full or shared std);
* :func:`sample_exploration_matrix` draws ``theta`` (SB3's ``sample_weights``);
* :func:`noise_variance` is the variance of ``latent @ theta`` (SB3's ``proba_distribution``
  without the ``epsilon`` it adds for numerical safety);
* :class:`NoiseSchedule` decides when to redraw and :class:`GSDENoise` holds the seeded state.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "SDE_EPSILON",
    "GSDENoise",
    "NoiseSchedule",
    "noise_variance",
    "sample_exploration_matrix",
    "sde_std",
]

#: The ``epsilon`` of SB3's ``StateDependentNoiseDistribution`` (used by the ``expln`` branch).
SDE_EPSILON = 1e-6


def _check_dim(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}.")


def sde_std(
    log_std: np.ndarray, *, use_expln: bool, full_std: bool, latent_dim: int, action_dim: int
) -> np.ndarray:
    """Standard deviation of the exploration matrix, exactly as SB3's ``get_std``.

    ``log_std`` is the learned parameter: shape ``[latent_dim, action_dim]`` when ``full_std``,
    ``[latent_dim, 1]`` otherwise (one std per latent feature, shared by all action dims and
    broadcast here to ``[latent_dim, action_dim]``).

    With ``use_expln`` the std is ``exp(log_std)`` where ``log_std <= 0`` and
    ``log1p(log_std + 1e-6) + 1`` where ``log_std > 0`` (SB3 adds its ``epsilon`` inside the
    ``log1p``), which grows only logarithmically; otherwise it is ``exp(log_std)``.  SB3 builds the
    expln branch by multiplying with masks, which turns an overflowing ``exp`` into ``nan``; this
    function selects with ``np.where`` instead, identical for every ``log_std`` below ~88.

    Returns a new float32 array of shape ``[latent_dim, action_dim]``.
    Raises ValueError when ``log_std`` has the wrong shape or is not finite.
    """
    _check_dim("latent_dim", latent_dim)
    _check_dim("action_dim", action_dim)
    arr = np.asarray(log_std)
    if not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(f"log_std must be a floating-point array, got dtype {arr.dtype}.")
    expected = (latent_dim, action_dim) if full_std else (latent_dim, 1)
    if arr.shape != expected:
        kind = "full_std" if full_std else "shared std (full_std=False)"
        raise ValueError(f"log_std has shape {arr.shape}, expected {expected} for {kind}.")
    arr = arr.astype(np.float32, copy=False)
    if not np.isfinite(arr).all():
        raise ValueError("log_std contains NaN or inf.")
    if use_expln:
        positive = arr > 0
        below = np.exp(np.minimum(arr, np.float32(0.0)))
        above = np.log1p(np.maximum(arr, np.float32(0.0)) + np.float32(SDE_EPSILON)) + np.float32(1.0)
        std = np.where(positive, above, below).astype(np.float32, copy=False)
    else:
        std = np.exp(arr)
    if full_std:
        return np.ascontiguousarray(std, dtype=np.float32)
    return np.ascontiguousarray(np.broadcast_to(std, (latent_dim, action_dim)), dtype=np.float32)


def _check_sigma(sigma: np.ndarray) -> np.ndarray:
    arr = np.asarray(sigma)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"sigma must be a non-empty [latent_dim, action_dim] matrix, got shape {arr.shape}.")
    if not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(f"sigma must be a floating-point array, got dtype {arr.dtype}.")
    arr = arr.astype(np.float32, copy=False)
    if not np.isfinite(arr).all():
        raise ValueError("sigma contains NaN or inf.")
    if (arr < 0).any():
        raise ValueError("sigma must be non-negative (it is a standard deviation).")
    return arr


def _draw(sigma: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    theta = rng.standard_normal(sigma.shape, dtype=np.float32)
    theta *= sigma
    return theta


def sample_exploration_matrix(sigma: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Draw an exploration matrix ``theta ~ N(0, sigma^2)`` element-wise.

    ``sigma`` is the ``[latent_dim, action_dim]`` output of :func:`sde_std`.  The result is a new
    float32 array of the same shape, drawn as ``standard_normal * sigma`` from ``rng``, so the same
    generator state always yields the same matrix.  Raises ValueError for a non-2-D, non-finite or
    negative ``sigma``.
    """
    return _draw(_check_sigma(sigma), rng)


def noise_variance(latent: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Variance of the gSDE noise ``latent @ theta`` given the latent features.

    Each action dim ``j`` gets ``sum_i latent_i^2 * sigma_ij^2``, i.e. ``(latent**2) @ sigma**2``.
    ``latent`` may be 1-D ``[latent_dim]`` (result ``[action_dim]``) or a batch
    ``[batch, latent_dim]`` (result ``[batch, action_dim]``).  SB3 adds ``1e-6`` to this variance
    before taking the square root for its log-probabilities; this helper returns the raw variance.
    """
    lat = np.asarray(latent)
    sig = np.asarray(sigma)
    if sig.ndim != 2:
        raise ValueError(f"sigma must be a [latent_dim, action_dim] matrix, got shape {sig.shape}.")
    if lat.ndim not in (1, 2) or lat.shape[-1] != sig.shape[0]:
        raise ValueError(
            f"latent has shape {lat.shape}, expected [{sig.shape[0]}] or [batch, {sig.shape[0]}] "
            f"to match sigma's {sig.shape}."
        )
    result: np.ndarray = np.square(lat) @ np.square(sig)
    return result


class NoiseSchedule:
    """When to redraw the exploration matrix within an episode.

    ``sample_freq = n >= 1`` redraws every ``n`` steps: at the steps where
    ``step_in_episode % n == 0`` (step 0, n, 2n, ...), so each episode start also gets a fresh
    matrix.  ``sample_freq = -1`` draws once per episode, at step 0 only.  ``n = 1`` is
    unstructured (per-step) exploration; the paper's gSDE-8 is ``n = 8``.
    """

    __slots__ = ("_sample_freq",)

    def __init__(self, sample_freq: int) -> None:
        if isinstance(sample_freq, bool) or not isinstance(sample_freq, int | np.integer):
            raise ValueError(f"sample_freq must be an integer, got {sample_freq!r}.")
        if sample_freq == 0 or sample_freq < -1:
            raise ValueError(
                f"sample_freq must be a positive number of steps or -1 (once per episode), got {sample_freq}."
            )
        self._sample_freq = int(sample_freq)

    @property
    def sample_freq(self) -> int:
        """The configured resample interval in steps, or -1 for once per episode."""
        return self._sample_freq

    def should_resample(self, step_in_episode: int) -> bool:
        """Whether a new matrix must be drawn before acting at ``step_in_episode`` (0 at reset)."""
        if step_in_episode < 0:
            raise ValueError(f"step_in_episode counts from 0 at reset, got {step_in_episode}.")
        if step_in_episode == 0:
            return True
        return self._sample_freq > 0 and step_in_episode % self._sample_freq == 0

    def __repr__(self) -> str:
        return f"NoiseSchedule(sample_freq={self._sample_freq})"


class GSDENoise:
    """Seeded gSDE noise state of one actor: sigma, the current exploration matrix and a counter.

    ``sigma`` is recomputed from ``log_std`` whenever the learner ships new weights
    (:meth:`set_log_std`); the current matrix is kept until the next :meth:`resample`, so a weight
    update never changes the noise in the middle of a sampling window.  All draws come from
    ``np.random.default_rng(seed)``: the sequence of matrices is a deterministic function of the
    seed and of the sigmas in force at each resample.

    No matrix exists until the first :meth:`resample` (the control loop draws one at step 0 of
    every episode, see :class:`NoiseSchedule`).  Matrices are returned read-only and are never
    mutated afterwards, so callers may keep references without copying.
    """

    __slots__ = (
        "_action_dim",
        "_full_std",
        "_latent_dim",
        "_resample_count",
        "_rng",
        "_sigma",
        "_theta",
        "_use_expln",
    )

    def __init__(
        self,
        log_std: np.ndarray,
        *,
        use_expln: bool,
        full_std: bool,
        latent_dim: int,
        action_dim: int,
        seed: int,
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}.")
        self._use_expln = bool(use_expln)
        self._full_std = bool(full_std)
        self._latent_dim = int(latent_dim)
        self._action_dim = int(action_dim)
        self._rng = np.random.default_rng(int(seed))
        self._sigma = self._compute_sigma(log_std)
        self._theta: np.ndarray | None = None
        self._resample_count = 0

    def _compute_sigma(self, log_std: np.ndarray) -> np.ndarray:
        sigma = sde_std(
            log_std,
            use_expln=self._use_expln,
            full_std=self._full_std,
            latent_dim=self._latent_dim,
            action_dim=self._action_dim,
        )
        sigma.flags.writeable = False
        return sigma

    def set_log_std(self, log_std: np.ndarray) -> None:
        """Take the ``log_std`` of newly received weights; it applies from the next resample on."""
        self._sigma = self._compute_sigma(log_std)

    def resample(self) -> np.ndarray:
        """Draw a new exploration matrix ``[latent_dim, action_dim]`` from the current sigma and return it."""
        theta = _draw(self._sigma, self._rng)
        theta.flags.writeable = False
        self._theta = theta
        self._resample_count += 1
        return theta

    @property
    def exploration_matrix(self) -> np.ndarray:
        """The current (read-only, float32) exploration matrix; RuntimeError before the first resample."""
        if self._theta is None:
            raise RuntimeError("No exploration matrix has been drawn yet: call resample() first.")
        return self._theta

    @property
    def sigma(self) -> np.ndarray:
        """The current (read-only, float32) std of the exploration matrix, ``[latent_dim, action_dim]``."""
        return self._sigma

    @property
    def resample_count(self) -> int:
        """How many matrices have been drawn since construction."""
        return self._resample_count

    @property
    def latent_dim(self) -> int:
        """Number of latent features (rows of the exploration matrix)."""
        return self._latent_dim

    @property
    def action_dim(self) -> int:
        """Number of action dims (columns of the exploration matrix)."""
        return self._action_dim
