"""The safe action and the ways a control loop falls back to it: pause, emergency stop and
non-finite input. Shared by the SAC loop (`loop.py`) and the on-policy worker (`rollout_loop.py`).

The safe action is the env's `safe_action` attribute if it has one, else zero clipped into the
action bounds. Holding it means one `env.step(safe_action)`: a robot env holds its last command.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import gymnasium as gym
import numpy as np
from steady_shared.ratelog import RateLimitedLog

from steady_actor.transport.link import ActorLink

log = logging.getLogger(__name__)


class SafeHold:
    """Sends the safe action and keeps the counts around it (non-finite episodes, estop reaction)."""

    def __init__(self, env: gym.Env[Any, Any], link: ActorLink, low: np.ndarray, high: np.ndarray) -> None:
        self.env = env
        self.link = link
        self.action = safe_action(env, low, high)
        self.estop_reaction_ms: float | None = None
        """Milliseconds from the estop command's arrival to the safe action sent (None: no estop)."""
        self.non_finite_episodes = 0
        """Episodes ended early because the env (or the policy) produced NaN or infinity."""
        self._log = RateLimitedLog(log)

    def hold(self) -> Any:
        """Send the safe action once and return what `env.step` returned."""
        return self.env.step(self.action)

    def unsafe_input(self, what: str) -> None:
        """Hold the safe action after non-finite input, so that the episode can end cleanly."""
        self.non_finite_episodes += 1
        self._log.warning("non_finite", f"{what}: holding the safe action and ending the episode")
        try:
            self.hold()
        except Exception:  # an env that cannot step now must not end the loop
            log.exception("could not send the safe action after non-finite input")

    def emergency_stop(self) -> None:
        """Hold the safe action once, wherever the loop was when the estop arrived (mid-episode, at
        a reset, paused, waiting), and note how long that took."""
        if self.estop_reaction_ms is not None:
            return
        try:
            self.hold()
        except Exception:  # an env that cannot step now (e.g. just terminated) must not hide the stop
            log.exception("could not send the safe action on emergency stop")
        arrived = self.link.estop_at
        self.estop_reaction_ms = (time.perf_counter() - arrived) * 1000.0 if arrived else 0.0


def safe_action(env: gym.Env[Any, Any], low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The action held on pause and emergency stop: the env's `safe_action`, else 0 clipped to bounds."""
    given = getattr(env.unwrapped, "safe_action", None)
    if given is not None:
        action = np.asarray(given, dtype=np.float32)
        if action.shape != low.shape or not np.all((action >= low) & (action <= high)):
            raise ValueError(f"the env's safe_action {action} must lie within the action bounds")
        return action
    return np.clip(np.zeros_like(low), low, high).astype(np.float32)
