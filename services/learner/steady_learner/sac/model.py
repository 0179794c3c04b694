"""Building and restoring the SB3 SAC model from the spaces an actor announced (`common.spaces`)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import SACParams
from steady_shared.protocol.messages import BoxSpace

from steady_learner.common.params import sb3_kwargs
from steady_learner.common.spaces import spaces_env
from steady_learner.sac.sde_obs import ObsSDESACPolicy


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
        **sb3_kwargs(params, exploration),
    )


def load_sac(path: Path, observation_space: BoxSpace, action_space: BoxSpace, *, device: str = "auto") -> SAC:
    """Reopen a checkpointed model with `SAC.load`, bound to the spaces it was trained on."""
    return SAC.load(path, env=spaces_env(observation_space, action_space), device=device)


def model_spaces(path: Path, cls: type[OffPolicyAlgorithm] = SAC) -> tuple[BoxSpace, BoxSpace]:
    """The observation and action spaces stored in a checkpoint of a `cls` model (SAC, TD3),
    without building the model."""
    model = cls.load(path, device="cpu")
    obs, act = model.observation_space, model.action_space
    if not isinstance(obs, gym.spaces.Box) or not isinstance(act, gym.spaces.Box):
        raise ValueError(f"{path}: only Box observation and action spaces are supported")
    return BoxSpace.of(obs.low, obs.high), BoxSpace.of(act.low, act.high)
