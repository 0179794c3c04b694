"""Scripted controllers for the simulated tasks, usable as intervention sources (``--intervene
steady_actor.intervention.experts:NAME``) and as the expert that records demonstrations.

Pendulum-v1 (observation ``[cos theta, sin theta, theta_dot]``, theta 0 upright, torque in [-2, 2]):
``pendulum_swingup`` pumps energy until the pole is near the top, then balances it; it always acts
(teleoperation for a whole episode). ``pendulum_catch`` acts only near the top (within
``CATCH_RAD`` of upright), as a person catching the pole would, and leaves the policy alone
elsewhere (once it has caught the pole it keeps it up for the rest of the episode).
``pendulum_rescue`` is a person who gives the policy its chances: it catches the pole near the top
for at most ``RESCUE_STEPS`` steps, then lets the policy act for at least as many before it catches
it again.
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


class Rescue:
    """Catches near the top for at most `burst` steps, then stays off for at least `rest` steps."""

    def __init__(self, burst: int, rest: int) -> None:
        self.burst, self.rest = burst, rest
        self._on = 0
        self._off = rest

    def start_episode(self) -> None:
        self._on, self._off = 0, self.rest

    def __call__(self, obs: np.ndarray, step: int) -> np.ndarray | None:
        if step == 0:
            self.start_episode()
        if self._on and self._on < self.burst:
            self._on += 1
            action = pendulum_catch(obs, step)
            if action is not None:
                return action
        if self._on:
            self._on, self._off = 0, 0
        if self._off < self.rest:
            self._off += 1
            return None
        action = pendulum_catch(obs, step)
        if action is not None:
            self._on = 1
        return action


RESCUE_STEPS = 20
pendulum_rescue = Rescue(burst=RESCUE_STEPS, rest=RESCUE_STEPS)
"""`steady-actor --intervene steady_actor.intervention.experts:pendulum_rescue`."""


def pendulum_catch(obs: np.ndarray, step: int) -> np.ndarray | None:
    """The balance controller within `CATCH_RAD` of upright; None (the policy acts) elsewhere."""
    theta, speed = _angle(obs)
    if abs(theta) >= CATCH_RAD:
        return None
    return np.array([_balance(theta, speed)], dtype=np.float32)
