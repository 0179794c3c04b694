"""Building and restoring the TD3 model, SB3's ``TD3`` with
:class:`~steady_learner.td3.policy.GSDETD3Policy`, from the spaces an actor announced (`common.spaces`)."""

from __future__ import annotations

from pathlib import Path

from stable_baselines3 import TD3
from steady_shared.params.td3 import TD3Params
from steady_shared.protocol.messages import BoxSpace

from steady_learner.common.params import sb3_kwargs
from steady_learner.common.spaces import spaces_env
from steady_learner.td3.policy import GSDETD3Policy

__all__ = ["build_td3", "load_td3"]


def build_td3(
    params: TD3Params,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    *,
    seed: int | None,
    device: str = "auto",
) -> TD3:
    """A fresh TD3 model for these spaces and hyperparameters (the paper's gSDE with use_sde)."""
    return TD3(
        GSDETD3Policy,
        spaces_env(observation_space, action_space),
        seed=seed,
        device=device,
        verbose=0,
        **sb3_kwargs(params),
    )


def load_td3(path: Path, observation_space: BoxSpace, action_space: BoxSpace, *, device: str = "auto") -> TD3:
    """Reopen a checkpointed model, bound to the spaces it was trained on."""
    return TD3.load(path, env=spaces_env(observation_space, action_space), device=device)
