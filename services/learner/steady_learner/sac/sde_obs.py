"""The original State-Dependent Exploration (SDE) for SAC: the noise function takes the observation.

gSDE (SB3's ``use_sde=True``) perturbs the mean with ``latent @ theta``, ``latent`` being the actor's
last hidden layer. The paper's ablation "exploration function input" compares it with the original SDE
(Rückstieß et al.), where the noise is ``features @ theta`` with the observation's features (here the
flattened observation itself). Everything else is SB3's gSDE actor and SAC update: only the input of
the exploration function changes, so ``theta`` is ``[obs_dim, action_dim]``.

Use ``SAC(ObsSDESACPolicy, env, use_sde=True, ...)``; ``SAC.load`` finds the class by its import path.
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.distributions import StateDependentNoiseDistribution
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn

__all__ = ["ObsSDEActor", "ObsSDESACPolicy"]


class ObsSDEActor(Actor):
    """SB3's SAC actor whose state-dependent noise is a function of the observation features."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if not self.use_sde:
            raise ValueError("the observation-input SDE policy needs use_sde=True")
        assert isinstance(self.action_dist, StateDependentNoiseDistribution)
        last_layer_dim = self.net_arch[-1] if len(self.net_arch) > 0 else self.features_dim
        self.mu, self.log_std = self.action_dist.proba_distribution_net(
            latent_dim=last_layer_dim, latent_sde_dim=self.features_dim, log_std_init=self.log_std_init
        )
        if self.clip_mean > 0.0:
            self.mu = nn.Sequential(self.mu, nn.Hardtanh(min_val=-self.clip_mean, max_val=self.clip_mean))

    def get_action_dist_params(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor, dict[str, th.Tensor]]:
        features = self.extract_features(obs, self.features_extractor)
        latent_pi = self.latent_pi(features)
        return self.mu(latent_pi), self.log_std, {"latent_sde": features}


class ObsSDESACPolicy(SACPolicy):
    """SB3's ``MlpPolicy`` for SAC with :class:`ObsSDEActor` as its actor."""

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return ObsSDEActor(**actor_kwargs).to(self.device)
