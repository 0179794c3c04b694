"""The paper's continuity cost: how much consecutive actions jump, relative to the action range.

Section "Compromise Between Smoothness and Performance" defines

    C = 100 * E_t[ ((a_{t+1} - a_t) / Delta_max)^2 ]

with ``Delta_max`` the largest possible change of the action, i.e. ``high - low`` per action dim.
The expectation runs over the ``T - 1`` consecutive pairs of an episode *and* over the action
dims, so that C lies in [0, 100]: 0 for a constant action and 100 for an action jumping from one
limit to the other at every step, whatever the number of action dims.  The paper uses the cost
during training (C_train) as a proxy for the wear-and-tear of the robot.

The real-robot table reports a second measure, the mean absolute difference between consecutive
actions; here it is taken on actions normalised to [-1, 1] (``2 (a - low) / (high - low) - 1``), so it
lies in [0, 2] whatever the robot's units (:func:`mean_abs_action_diff`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ContinuityMeter", "continuity_cost", "mean_abs_action_diff"]


def _bounds(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo = np.atleast_1d(np.asarray(low, dtype=np.float64))
    hi = np.atleast_1d(np.asarray(high, dtype=np.float64))
    if lo.ndim != 1 or hi.shape != lo.shape:
        raise ValueError(f"low and high must be 1-D arrays of the same shape, got {lo.shape} and {hi.shape}.")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ValueError("low and high must be finite: the continuity cost normalises by high - low.")
    if not (lo < hi).all():
        raise ValueError("low must be strictly below high in every action dim.")
    return lo, hi


def _normalised_steps(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``(a[t+1] - a[t]) / (high - low)`` for an episode's actions ``[T, action_dim]`` (empty if T < 2)."""
    lo, hi = _bounds(low, high)
    arr = np.asarray(actions, dtype=np.float64)
    if arr.size == 0:
        return np.empty((0, lo.shape[0]))
    if arr.ndim != 2 or arr.shape[1] != lo.shape[0]:
        raise ValueError(f"actions must have shape [T, {lo.shape[0]}], got {arr.shape}.")
    if not np.isfinite(arr).all():
        raise ValueError("actions contain NaN or inf.")
    steps: np.ndarray = np.diff(arr, axis=0) / (hi - lo)
    return steps


def continuity_cost(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    """Continuity cost of one episode's actions ``[T, action_dim]`` in env units.

    ``C = 100 * mean over t < T-1 and over dims j of ((a[t+1, j] - a[t, j]) / (high[j] - low[j]))**2``.
    Episodes with fewer than two actions have no transition and cost 0.0.  Computed in float64.
    Raises ValueError for a shape that does not match the bounds or for non-finite actions/bounds.
    """
    steps = _normalised_steps(actions, low, high)
    return float(100.0 * np.mean(np.square(steps))) if steps.size else 0.0


def mean_abs_action_diff(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    """Mean over consecutive pairs and dims of ``|a[t+1] - a[t]|`` on actions normalised to [-1, 1].

    0.0 for fewer than two actions; the same checks as :func:`continuity_cost`.
    """
    steps = _normalised_steps(actions, low, high)
    return float(2.0 * np.mean(np.abs(steps))) if steps.size else 0.0


class ContinuityMeter:
    """Running continuity cost for the control loop: O(1) time and memory per :meth:`update`.

    Keeps the previous action, the sum of normalised squared differences and the number of
    transitions; :attr:`value` equals :func:`continuity_cost` of every action passed since the last
    :meth:`reset` (up to float64 rounding). A step some intervention source commanded
    (``update(action, intervened=True)``) is no action of the policy: the pairs it belongs to are
    left out, so the cost runs over consecutive pairs of policy steps only.

    The arithmetic is on Python floats (float64, as the batch functions): a robot has a handful of
    action dims, where a loop over them costs less than numpy's per-call overhead (1 us a step for
    one dim against 8 with numpy's nine calls, 5 us at 30 dims; beyond about 60 dims numpy would be
    cheaper).
    """

    __slots__ = ("_abs_sum", "_count", "_prev", "_range", "_shape", "_sum")

    def __init__(self, low: np.ndarray, high: np.ndarray) -> None:
        lo, hi = _bounds(low, high)
        self._shape: tuple[int] = lo.shape  # (action_dim,)
        self._range: list[float] = (hi - lo).tolist()
        self._prev: list[float] | None = None  # the last action, when it was a policy step
        self._sum = 0.0
        self._abs_sum = 0.0
        self._count = 0  # consecutive pairs of policy steps counted

    def reset(self) -> None:
        """Forget the episode: the next action starts a new sequence."""
        self._sum = 0.0
        self._abs_sum = 0.0
        self._count = 0
        self._prev = None

    def update(self, action: np.ndarray, *, intervened: bool = False) -> None:
        """Account for the next action (env units, shape ``[action_dim]``); an ``intervened`` one
        only breaks the sequence."""
        if type(action) is np.ndarray and action.shape == self._shape:
            values: list[float] = action.tolist()  # float32 and float64 alike give exact floats
        else:
            a = np.asarray(action, dtype=np.float64)
            if a.shape != self._shape:
                raise ValueError(f"action must have shape {self._shape}, got {a.shape}.")
            values = a.tolist()
        # NaN and infinity reach the sum; a finite sum is proof, a non-finite one (huge finite
        # values can overflow it) is checked value by value
        if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):
            raise ValueError("action contains NaN or inf.")
        if intervened:
            self._prev = None
            return
        prev = self._prev
        if prev is not None:
            squares = absolutes = 0.0
            for value, before, span in zip(values, prev, self._range, strict=True):
                d = (value - before) / span
                squares += d * d
                absolutes += abs(d)
            self._sum += squares
            self._abs_sum += absolutes
            self._count += 1
        self._prev = values

    @property
    def transitions(self) -> int:
        """Number of consecutive pairs of policy steps seen since the last reset."""
        return self._count

    @property
    def value(self) -> float:
        """Continuity cost of the pairs seen since the last reset (0.0 before the first)."""
        if self._count < 1:
            return 0.0
        return 100.0 * self._sum / (self._count * len(self._range))

    @property
    def mean_abs_diff(self) -> float:
        """:func:`mean_abs_action_diff` of the pairs seen since the last reset (0.0 before the first)."""
        if self._count < 1:
            return 0.0
        return 2.0 * self._abs_sum / (self._count * len(self._range))
