"""The spaces an actor announced, as the gymnasium objects SB3 builds a model from.

The learner never imports the robot's environment. SB3 still wants an env object to read spaces from,
so it gets `SpacesOnlyEnv`, which declares the spaces and refuses to be stepped.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from steady_shared.protocol.messages import BoxSpace


class SpacesOnlyEnv(gym.Env[np.ndarray, np.ndarray]):
    """An environment that only declares spaces: the actors step the real one."""

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Box) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        raise RuntimeError("the learner never steps an environment: actors do")

    def step(self, action: np.ndarray) -> Any:
        raise RuntimeError("the learner never steps an environment: actors do")


def to_gym_box(space: BoxSpace) -> gym.spaces.Box:
    """The gymnasium Box for a protocol BoxSpace."""
    return gym.spaces.Box(low=space.low, high=space.high, dtype=np.float32)


def spaces_env(observation_space: BoxSpace, action_space: BoxSpace) -> SpacesOnlyEnv:
    """A SpacesOnlyEnv for the spaces an actor announced."""
    if not np.all(np.isfinite(action_space.low)) or not np.all(np.isfinite(action_space.high)):
        raise ValueError("the action space must have finite bounds (SAC squashes actions into them)")
    return SpacesOnlyEnv(to_gym_box(observation_space), to_gym_box(action_space))
