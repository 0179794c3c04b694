"""Building and restoring the SB3 SAC model from the spaces an actor announced.

The learner never imports the robot's environment. SB3 still wants an env object to read spaces from,
so it gets `SpacesOnlyEnv`, which declares the spaces and refuses to be stepped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from steady_shared.exploration import Exploration
from steady_shared.messages import BoxSpace

from .params import SACParams
from .sde_obs import ObsSDESACPolicy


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


def build_sac(
    params: SACParams,
    exploration: Exploration,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    *,
    seed: int | None,
    tensorboard_log: Path | None,
    device: str = "auto",
) -> SAC:
    """A fresh SAC model for these spaces and hyperparameters, with the policy `exploration` trains:
    gSDE (`use_sde=True`), the observation-input SDE policy, or SAC's unstructured Gaussian."""
    policy: str | type[ObsSDESACPolicy] = (
        ObsSDESACPolicy if exploration.distribution == "sde_obs" else "MlpPolicy"
    )
    return SAC(
        policy,
        spaces_env(observation_space, action_space),
        seed=seed,
        tensorboard_log=str(tensorboard_log) if tensorboard_log else None,
        device=device,
        verbose=0,
        **params.sb3_kwargs(exploration),
    )


def load_sac(path: Path, observation_space: BoxSpace, action_space: BoxSpace, *, device: str = "auto") -> SAC:
    """Reopen a checkpointed model with `SAC.load`, bound to the spaces it was trained on."""
    return SAC.load(path, env=spaces_env(observation_space, action_space), device=device)


def model_spaces(path: Path) -> tuple[BoxSpace, BoxSpace]:
    """The observation and action spaces stored in a checkpoint, without building the model."""
    model = SAC.load(path, device="cpu")
    obs, act = model.observation_space, model.action_space
    if not isinstance(obs, gym.spaces.Box) or not isinstance(act, gym.spaces.Box):
        raise ValueError(f"{path}: only Box observation and action spaces are supported")
    return BoxSpace.of(obs.low, obs.high), BoxSpace.of(act.low, act.high)
