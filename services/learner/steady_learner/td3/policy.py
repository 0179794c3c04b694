"""TD3 with the paper's gSDE, on SB3's TD3 (which has none since stable-baselines3 1.0).

The paper's TD3 + gSDE (its TD3 table; stable-baselines3 0.x had it): the actor stays TD3's
deterministic ``mu(s) = tanh(W latent(s) + b)`` and is trained by SB3's ``TD3.train()`` unchanged;
exploration adds ``latent(s) @ theta`` to that squashed action and clips it to [-1, 1], with theta ~
N(0, sigma^2) redrawn every n steps on the robot. ``sigma = exp(log_std)`` (``[latent_dim,
action_dim]``, from ``log_std_init``) is not touched by the actor's or critics' losses: it is learned
by a small on-policy objective of its own (:mod:`steady_learner.td3.exploration_std`) with a value
function ``vf_net`` and its own Adam (``lr_sde``).

:class:`GSDETD3Policy` is SB3's TD3 ``MlpPolicy`` plus those three (only with ``use_sde``); the model is
SB3's own ``TD3(GSDETD3Policy, ...)``, so plain ``TD3.load`` reads a checkpoint (it finds the policy class
by its import path; the std's optimizer state is kept beside it, :data:`SDE_OPTIMIZER_FILE`).
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

__all__ = ["SDE_OPTIMIZER_FILE", "GSDETD3Policy"]

SDE_OPTIMIZER_FILE = "sde_optimizer.pt"
"""The gSDE optimizer's state in a checkpoint folder (SB3's TD3.load would refuse it inside model.zip)."""
STD_EPSILON = 1e-6
"""Added to the variance, as SB3's StateDependentNoiseDistribution does."""


class GSDETD3Policy(TD3Policy):
    """SB3's TD3 policy with the paper's gSDE exploration parameters when ``use_sde`` is true."""

    def __init__(
        self,
        *args: Any,
        use_sde: bool = False,
        log_std_init: float = -3.0,
        lr_sde: float = 1.5e-3,
        **kwargs: Any,
    ) -> None:
        self.use_sde = use_sde
        self.log_std_init = log_std_init
        self.lr_sde = lr_sde
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        if not self.use_sde:
            return
        action_dim = int(self.action_space.shape[0])  # type: ignore[index]
        self.log_std = nn.Parameter(th.full((self.latent_dim, action_dim), float(self.log_std_init)))
        obs_dim = int(self.observation_space.shape[0])  # type: ignore[index]
        self.vf_net = nn.Sequential(*create_mlp(obs_dim, 1, list(self.actor.net_arch), self.activation_fn))
        self.sde_optimizer = th.optim.Adam([self.log_std, *self.vf_net.parameters()], lr=self.lr_sde)
        self.to(self.device)

    @property
    def latent_dim(self) -> int:
        """Width of the actor's last hidden layer (the observation's for an empty net_arch)."""
        arch = self.actor.net_arch
        return int(arch[-1]) if arch else int(self.actor.features_dim)

    def latent(self, obs: th.Tensor) -> th.Tensor:
        """The actor's last hidden layer: ``actor.mu`` without its final Linear and Tanh."""
        features = self.actor.extract_features(obs, self.actor.features_extractor)
        hidden = list(self.actor.mu)[:-2]
        for module in hidden:
            features = module(features)
        return features

    def exploration_distribution(self, obs: th.Tensor) -> th.distributions.Normal:
        """The distribution of the robot's gSDE action for `obs`, in [-1, 1] units before the clip:
        mean ``mu(s)``, variance ``(latent(s)^2) @ sigma^2`` per action dimension (the latent is
        detached: only sigma and the value function learn from this objective)."""
        with th.no_grad():
            mean = self.actor(obs)
            latent = self.latent(obs)
        variance = th.mm(latent**2, th.exp(self.log_std) ** 2)
        return th.distributions.Normal(mean, th.sqrt(variance + STD_EPSILON))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(use_sde=self.use_sde, log_std_init=self.log_std_init, lr_sde=self.lr_sde)
        return data
