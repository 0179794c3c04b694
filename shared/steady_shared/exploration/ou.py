"""Ornstein–Uhlenbeck action noise, torch-free: the paper's "OU noise" baseline.

The paper compares gSDE with correlated noise from an Ornstein–Uhlenbeck process (``sigma = 0.2``).
This module reproduces stable-baselines3's ``OrnsteinUhlenbeckActionNoise`` exactly: the
Euler–Maruyama discretisation

    x_{t+1} = x_t + theta * (mean - x_t) * dt + sigma * sqrt(dt) * eps_t,   eps_t ~ N(0, 1)

with ``mean = 0`` and ``x_0 = 0``, the state kept in float64 and each sample returned as float32.
The only difference is where the normal draws come from: SB3 calls the global ``np.random.normal``,
this class draws from its own ``np.random.default_rng(seed)``, so actors are reproducible and do not
share a stream.

The recurrence is an AR(1) process ``x_{t+1} = phi * x_t + s * eps_t`` with ``phi = 1 - theta * dt``
and ``s = sigma * sqrt(dt)``, which gives the two closed forms below:

* :func:`ou_autocorrelation` — the autocorrelation at a lag of ``k`` steps, ``phi ** k``;
* :func:`ou_stationary_std` — the stationary std, ``sigma / sqrt(theta * (2 - theta * dt))``
  (``sigma / sqrt(2 * theta)`` in the continuous-time limit ``dt -> 0``).

With SB3's defaults (``theta = 0.15``, ``dt = 0.01``) ``phi = 0.9985``: the noise decorrelates over
roughly ``1 / (theta * dt) ~ 667`` steps and the stationary std is ``~1.83 * sigma``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["OrnsteinUhlenbeckNoise", "ou_autocorrelation", "ou_stationary_std"]


def _check_dim(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}.")


def _check_real(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a real number, got {value!r}.")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}.")
    return out


def _check_params(sigma: float, theta: float, dt: float) -> tuple[float, float, float]:
    s = _check_real("sigma", sigma)
    th = _check_real("theta", theta)
    step = _check_real("dt", dt)
    if s < 0:
        raise ValueError(f"sigma must be non-negative (it scales the noise), got {sigma!r}.")
    if th < 0:
        raise ValueError(f"theta must be non-negative (it is a rate of mean reversion), got {theta!r}.")
    if step <= 0:
        raise ValueError(f"dt must be positive, got {dt!r}.")
    if th * step >= 2:
        raise ValueError(
            f"theta * dt must be below 2 for the discretised process to stay bounded, "
            f"got theta={theta!r}, dt={dt!r} (theta * dt = {th * step!r})."
        )
    return s, th, step


def ou_autocorrelation(theta: float, dt: float, lag: int) -> float:
    """Autocorrelation of the stationary discretised OU process at ``lag`` steps: ``(1 - theta*dt)**lag``.

    This is the AR(1) prediction for the recurrence :class:`OrnsteinUhlenbeckNoise` runs (it
    approaches the continuous ``exp(-theta * lag * dt)`` as ``dt -> 0``); it does not depend on
    ``sigma``.  ``lag`` is a non-negative integer number of steps (lag 0 gives 1.0).
    Raises ValueError for a negative or non-finite ``theta``, a non-positive ``dt``,
    ``theta * dt >= 2`` or a lag that is not a non-negative integer.
    """
    _, th, step = _check_params(0.0, theta, dt)
    if isinstance(lag, bool) or not isinstance(lag, int | np.integer) or lag < 0:
        raise ValueError(f"lag must be a non-negative integer number of steps, got {lag!r}.")
    return float((1.0 - th * step) ** int(lag))


def ou_stationary_std(sigma: float, theta: float, dt: float) -> float:
    """Stationary standard deviation of the discretised OU process, per action dim.

    For ``x' = phi * x + s * eps`` with ``phi = 1 - theta*dt`` and ``s = sigma*sqrt(dt)`` the
    stationary variance is ``s**2 / (1 - phi**2) = sigma**2 / (theta * (2 - theta*dt))``.
    Raises ValueError for ``theta == 0`` (a random walk has no stationary distribution) and for the
    same invalid parameters as :func:`ou_autocorrelation` (``sigma`` must be non-negative).
    """
    s, th, step = _check_params(sigma, theta, dt)
    if th == 0:
        raise ValueError("theta must be positive for a stationary std: theta = 0 is a random walk.")
    return s / math.sqrt(th * (2.0 - th * step))


class OrnsteinUhlenbeckNoise:
    """Seeded OU exploration noise for one actor, identical in law to SB3's ``OrnsteinUhlenbeckActionNoise``.

    Each :meth:`sample` advances every action dim independently by SB3's recurrence (see the module
    docstring) and returns the new state as a fresh float32 array ``[action_dim]``; the state itself
    is kept in float64, as in SB3 (whose ``mean`` is a float64 array).  Given the same standard
    normal draws the outputs equal SB3's bit for bit.  :meth:`reset` puts the state back to 0, as
    SB3 does at every episode start.

    Like SB3's, the noise is meant to be added to the policy's action in the normalised ``[-1, 1]``
    action space (then clipped), so ``sigma`` is a fraction of half the action range.
    ``theta = 0`` is allowed (a random walk, whose spread grows without bound).

    Raises ValueError naming the field for a bad ``action_dim``, ``sigma`` (negative), ``theta``
    (negative), ``dt`` (non-positive), ``theta * dt >= 2`` or a ``seed`` that is not a non-negative
    integer.
    """

    __slots__ = ("_action_dim", "_dt", "_mean", "_rng", "_sigma", "_state", "_theta")

    def __init__(
        self,
        action_dim: int,
        *,
        sigma: float = 0.2,
        theta: float = 0.15,
        dt: float = 1e-2,
        seed: int,
    ) -> None:
        _check_dim("action_dim", action_dim)
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}.")
        self._sigma, self._theta, self._dt = _check_params(sigma, theta, dt)
        self._action_dim = int(action_dim)
        self._rng = np.random.default_rng(int(seed))
        self._mean = np.zeros(self._action_dim, dtype=np.float64)
        self._state = np.zeros(self._action_dim, dtype=np.float64)

    def reset(self) -> None:
        """Put the process back to its start, 0 in every dim (the generator is not reseeded)."""
        self._state = np.zeros(self._action_dim, dtype=np.float64)

    def sample(self) -> np.ndarray:
        """Advance the process one step and return the new noise as a new float32 array ``[action_dim]``."""
        eps = self._rng.standard_normal(self._action_dim)
        # Same operations in the same order as SB3, so equal draws give bit-identical states.
        self._state = (
            self._state
            + self._theta * (self._mean - self._state) * self._dt
            + self._sigma * np.sqrt(self._dt) * eps
        )
        return self._state.astype(np.float32)

    __call__ = sample

    @property
    def state(self) -> np.ndarray:
        """The current state (float64, read-only copy): the last sample before float32 rounding."""
        out = self._state.copy()
        out.flags.writeable = False
        return out

    @property
    def action_dim(self) -> int:
        """Number of action dims."""
        return self._action_dim

    @property
    def sigma(self) -> float:
        """Scale of the driving noise."""
        return self._sigma

    @property
    def theta(self) -> float:
        """Rate of mean reversion."""
        return self._theta

    @property
    def dt(self) -> float:
        """Time step of the discretisation."""
        return self._dt

    @property
    def stationary_std(self) -> float:
        """:func:`ou_stationary_std` of this process; ValueError when ``theta == 0``."""
        return ou_stationary_std(self._sigma, self._theta, self._dt)

    def __repr__(self) -> str:
        return (
            f"OrnsteinUhlenbeckNoise(action_dim={self._action_dim}, sigma={self._sigma}, "
            f"theta={self._theta}, dt={self._dt})"
        )
