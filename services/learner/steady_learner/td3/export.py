"""Export the actor of a TD3 model (SB3's ``TD3`` with :class:`~steady_learner.td3.policy.GSDETD3Policy`)
for the robots' numpy policy, :class:`~steady_shared.policies.sac_actor.SACActorPolicy`.

TD3's ``actor.mu`` is ``[Linear, act] * k + [Linear, Tanh]``: the hidden pairs become
``latent.{i}.weight`` / ``latent.{i}.bias``, the last Linear ``mu.weight`` / ``mu.bias``, and with
gSDE the policy's ``log_std`` goes along (distribution ``additive_sde``; ``deterministic`` without).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.torch_layers import FlattenExtractor
from steady_shared.policies.sac_actor import PolicyConfig
from torch import nn

from steady_learner.common.torch_export import activation_name, tensor_array
from steady_learner.td3.policy import GSDETD3Policy

__all__ = ["export_td3_actor"]


def export_td3_actor(model: TD3) -> tuple[dict[str, np.ndarray], PolicyConfig]:
    """Float32 copies of the actor's arrays and the config the numpy policy loads them with;
    ValueError when the model is not one the numpy policy reproduces exactly."""
    policy = model.policy
    if not isinstance(policy, GSDETD3Policy):
        raise ValueError(f"export_td3_actor expects a GSDETD3Policy, got {type(policy).__name__}.")
    obs_space, action_space = model.observation_space, model.action_space
    for name, space in (("observation", obs_space), ("action", action_space)):
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"the numpy policy needs a 1-D Box {name} space, got {space}.")
    actor = policy.actor
    if type(actor.features_extractor) is not FlattenExtractor:
        raise ValueError(
            f"the numpy policy only supports FlattenExtractor, got {type(actor.features_extractor).__name__}."
        )
    modules = list(actor.mu)
    if len(modules) < 2 or len(modules) % 2 or type(modules[-1]) is not nn.Tanh:
        raise ValueError(f"actor.mu must be [Linear, activation] * k + [Linear, Tanh], got {actor.mu}.")
    arrays: dict[str, np.ndarray] = {}
    names: set[str] = set()
    net_arch: list[int] = []
    for i in range(0, len(modules) - 2, 2):
        linear, act = modules[i], modules[i + 1]
        if type(linear) is not nn.Linear or linear.bias is None:
            raise ValueError(f"actor.mu[{i}] must be an nn.Linear with bias, got {linear}.")
        names.add(activation_name(act))
        arrays[f"latent.{i // 2}.weight"] = tensor_array(linear.weight)
        arrays[f"latent.{i // 2}.bias"] = tensor_array(linear.bias)
        net_arch.append(int(linear.out_features))
    if len(names) > 1:
        raise ValueError(f"actor.mu mixes activations {sorted(names)}; the numpy policy needs a single one.")
    last = modules[-2]
    if type(last) is not nn.Linear or last.bias is None:
        raise ValueError(f"actor.mu[-2] must be an nn.Linear with bias, got {last}.")
    arrays["mu.weight"] = tensor_array(last.weight)
    arrays["mu.bias"] = tensor_array(last.bias)
    if policy.use_sde:
        arrays["log_std"] = tensor_array(policy.log_std)
    config = PolicyConfig(
        activation=names.pop() if names else "relu",  # no hidden layer: never applied
        clip_mean=0.0,
        use_expln=False,
        full_std=True,
        net_arch=net_arch,
        distribution="additive_sde" if policy.use_sde else "deterministic",
    )
    return arrays, config
