"""Turning received `PolicyWeights` into the numpy policy the run's algorithm acts with.

A SAC run ships the arrays of `SACActorPolicy`; a PPO or A2C run those of `ActorCriticPolicy`
(config = `ActorCriticConfig.to_dict()`). Either may carry frozen observation statistics
(`steady_shared.policies.obs_normalization`): they are taken out first and returned as the normalizer the
policy's input goes through.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from steady_shared.policies.actor_critic import ActorCriticConfig, ActorCriticPolicy
from steady_shared.policies.obs_normalization import ObsNormalizer, split_normalization
from steady_shared.policies.sac_actor import PolicyConfig, SACActorPolicy
from steady_shared.protocol.messages import ON_POLICY_ALGORITHMS, PolicyWeights

__all__ = ["Ready", "build_policy"]


class Ready(NamedTuple):
    """Decoded weights ready to be installed: the policy, its message and its obs normalizer."""

    policy: SACActorPolicy | ActorCriticPolicy
    weights: PolicyWeights
    normalizer: ObsNormalizer | None


def build_policy(
    weights: PolicyWeights,
    algorithm: str,
    action_low: np.ndarray,
    action_high: np.ndarray,
    *,
    obs_dim: int,
    action_dim: int,
) -> Ready:
    """The policy of `algorithm` ("sac", "ppo" or "a2c") from `weights`; ValueError naming what is
    wrong (an array, a config key, the normalization, or sizes other than this actor's)."""
    normalizer, arrays, config = split_normalization(weights.arrays, weights.config, obs_dim)
    policy: SACActorPolicy | ActorCriticPolicy
    if algorithm in ON_POLICY_ALGORITHMS:
        policy = ActorCriticPolicy.from_arrays(
            arrays, ActorCriticConfig.from_dict(config), action_low, action_high
        )
    else:
        policy = SACActorPolicy.from_arrays(arrays, PolicyConfig.from_dict(config), action_low, action_high)
    if policy.obs_dim != obs_dim or policy.action_dim != action_dim:
        raise ValueError(
            f"a policy for {policy.obs_dim} observations and {policy.action_dim} actions does not "
            f"fit this actor's {obs_dim} and {action_dim}"
        )
    return Ready(policy, weights, normalizer)
