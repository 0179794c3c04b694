"""Scripted controllers for the simulated tasks, usable as intervention sources (``--intervene
steady_actor.intervention.experts:NAME``) and as the expert that records demonstrations.

Pendulum-v1 (observation ``[cos theta, sin theta, theta_dot]``, theta 0 upright, torque in [-2, 2]):
``pendulum_swingup`` pumps energy until the pole is near the top, then balances it; it always acts
(teleoperation for a whole episode). ``pendulum_catch`` acts only near the top (within
``CATCH_RAD`` of upright), as a person catching the pole would, and leaves the policy alone
elsewhere.
"""

from __future__ import annotations

import math

import numpy as np

MAX_TORQUE = 2.0
CATCH_RAD = 0.5
"""``pendulum_catch`` takes over within this angle of upright."""
_GRAVITY_TERM = 15.0  # 3 g / (2 l) with Pendulum-v1's g = 10, l = 1


def _angle(obs: np.ndarray) -> tuple[float, float]:
    cos, sin, speed = (float(v) for v in np.asarray(obs, dtype=np.float64).reshape(-1)[:3])
    return math.atan2(sin, cos), speed


def _balance(theta: float, speed: float) -> float:
    return float(np.clip(-(10.0 * theta + 2.0 * speed), -MAX_TORQUE, MAX_TORQUE))


def pendulum_swingup(obs: np.ndarray, step: int) -> np.ndarray:
    """Energy pumping far from the top, a PD balance near it."""
    theta, speed = _angle(obs)
    if abs(theta) < CATCH_RAD:
        return np.array([_balance(theta, speed)], dtype=np.float32)
    energy = 0.5 * speed**2 / 3.0 + (_GRAVITY_TERM / 3.0) * (math.cos(theta) - 1.0)  # 0 at rest on top
    push = MAX_TORQUE if speed >= 0 else -MAX_TORQUE
    return np.array([push if energy < 0 else -push * 0.5], dtype=np.float32)


def pendulum_catch(obs: np.ndarray, step: int) -> np.ndarray | None:
    """The balance controller within `CATCH_RAD` of upright; None (the policy acts) elsewhere."""
    theta, speed = _angle(obs)
    if abs(theta) >= CATCH_RAD:
        return None
    return np.array([_balance(theta, speed)], dtype=np.float32)
