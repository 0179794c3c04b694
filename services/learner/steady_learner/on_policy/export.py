"""Export the policy of a stable-baselines3 PPO or A2C model for the robots' numpy actor-critic.

:func:`export_actor_critic` reads ``model.policy`` (an ``ActorCriticPolicy``) and returns the
float32 arrays and :class:`~steady_shared.policies.actor_critic.ActorCriticConfig` that
:meth:`ActorCriticPolicy.from_arrays <steady_shared.policies.actor_critic.ActorCriticPolicy.from_arrays>`
loads; :func:`actor_critic_bounds` gives the action bounds it clips or rescales to.  Only the setups
the numpy policy reproduces exactly are accepted; anything else raises ValueError with the reason.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.distributions import DiagGaussianDistribution, StateDependentNoiseDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from steady_shared.policies.actor_critic import ActorCriticConfig
from torch import nn

from steady_learner.common.torch_export import activation_name, tensor_array

__all__ = ["actor_critic_bounds", "export_actor_critic"]


def _policy(model: PPO | A2C) -> ActorCriticPolicy:
    if not isinstance(model, PPO | A2C):
        raise ValueError(f"expected a stable_baselines3 PPO or A2C model, got {type(model).__name__}.")
    policy = model.policy
    if type(policy) is not ActorCriticPolicy:
        raise ValueError(
            f"the numpy actor-critic reproduces ActorCriticPolicy only, got {type(policy).__name__}."
        )
    return policy


def _net(seq: nn.Sequential, prefix: str, arrays: dict[str, np.ndarray], names: set[str]) -> list[int]:
    modules = list(seq)
    if len(modules) % 2:
        raise ValueError(f"mlp_extractor {prefix} net must alternate Linear and activation modules.")
    sizes: list[int] = []
    for i in range(0, len(modules), 2):
        linear, act = modules[i], modules[i + 1]
        if type(linear) is not nn.Linear or linear.bias is None:
            raise ValueError(
                f"mlp_extractor {prefix} net [{i}] must be an nn.Linear with bias, got {linear}."
            )
        names.add(activation_name(act))
        arrays[f"{prefix}.{i // 2}.weight"] = tensor_array(linear.weight)
        arrays[f"{prefix}.{i // 2}.bias"] = tensor_array(linear.bias)
        sizes.append(int(linear.out_features))
    return sizes


def export_actor_critic(model: PPO | A2C) -> tuple[dict[str, np.ndarray], ActorCriticConfig]:
    """Copy ``model.policy`` into numpy arrays plus the config describing its structure.

    Array names: ``pi.{i}.weight`` / ``pi.{i}.bias`` and ``vf.{i}.*`` for the hidden layers of
    ``mlp_extractor.policy_net`` / ``value_net`` (torch layout ``[out, in]``), ``mu.*``
    (``action_net``), ``value.*`` (``value_net``) and ``log_std``.  All are fresh float32 copies.

    Raises ValueError for anything the numpy policy cannot reproduce: another algorithm or policy
    class, a non 1-D Box observation or action space, a features extractor other than
    ``FlattenExtractor``, gSDE with ``learn_features``, or unsupported, mixed or bias-free layers.
    """
    policy = _policy(model)
    for name, space in (("observation", model.observation_space), ("action", model.action_space)):
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"the numpy actor-critic needs a 1-D Box {name} space, got {space}.")
    for extractor in (policy.pi_features_extractor, policy.vf_features_extractor):
        if type(extractor) is not FlattenExtractor:
            raise ValueError(
                f"the numpy actor-critic only supports FlattenExtractor, got {type(extractor).__name__}."
            )
    dist = policy.action_dist
    if isinstance(dist, StateDependentNoiseDistribution):
        if dist.learn_features:
            raise ValueError("gSDE with learn_features=True is not supported by the numpy actor-critic.")
        use_sde, use_expln, full_std = True, bool(dist.use_expln), bool(dist.full_std)
        squash = dist.bijector is not None
    elif type(dist) is DiagGaussianDistribution:
        use_sde, use_expln, full_std, squash = False, False, True, False
    else:
        raise ValueError(f"unsupported action distribution {type(dist).__name__}.")

    arrays: dict[str, np.ndarray] = {}
    names: set[str] = set()
    pi_arch = _net(policy.mlp_extractor.policy_net, "pi", arrays, names)
    vf_arch = _net(policy.mlp_extractor.value_net, "vf", arrays, names)
    if len(names) > 1:
        raise ValueError(f"mlp_extractor mixes activations {sorted(names)}; the numpy policy needs one.")
    if names:
        activation = names.pop()
    else:
        # No hidden layer: the activation is never applied, so any name describes the network.
        try:
            activation = activation_name(policy.activation_fn())
        except ValueError:
            activation = "tanh"
    for attr, key in (("action_net", "mu"), ("value_net", "value")):
        linear = getattr(policy, attr)
        if type(linear) is not nn.Linear or linear.bias is None:
            raise ValueError(f"policy.{attr} must be an nn.Linear with bias, got {linear}.")
        arrays[f"{key}.weight"] = tensor_array(linear.weight)
        arrays[f"{key}.bias"] = tensor_array(linear.bias)
    arrays["log_std"] = tensor_array(policy.log_std)
    config = ActorCriticConfig(
        activation=activation,
        pi_arch=pi_arch,
        vf_arch=vf_arch,
        use_sde=use_sde,
        use_expln=use_expln,
        full_std=full_std,
        squash_output=squash,
    )
    return arrays, config


def actor_critic_bounds(model: PPO | A2C) -> tuple[np.ndarray, np.ndarray]:
    """Float32 copies of the model's action bounds ``(low, high)``; ValueError if not finite Box."""
    space = model.action_space
    if not isinstance(space, spaces.Box):
        raise ValueError(f"the numpy actor-critic needs a Box action space, got {space}.")
    low = np.asarray(space.low, dtype=np.float32).copy()
    high = np.asarray(space.high, dtype=np.float32).copy()
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise ValueError("the numpy actor-critic needs finite action bounds (it clips or rescales to them).")
    return low, high
