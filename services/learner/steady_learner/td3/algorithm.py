"""TD3 behind the learner's algorithm seam: SAC's replay, update schedule, credit, guard and publishing
(:class:`~steady_learner.sac.algorithm.SACAlgorithm`) with SB3's TD3 update, and with gSDE the
paper's on-policy step on the exploration std once per rollout (:mod:`steady_learner.td3.exploration_std`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import TD3
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.td3 import TD3Params
from steady_shared.policies.sac_actor import PolicyConfig
from steady_shared.protocol.messages import BoxSpace, TransitionBatch

from steady_learner.sac.algorithm import SACAlgorithm
from steady_learner.sac.replay_buffer import scale_actions
from steady_learner.settings import LearnerSettings
from steady_learner.td3.exploration_std import ExplorationStd
from steady_learner.td3.export import export_td3_actor
from steady_learner.td3.model import build_td3, load_td3
from steady_learner.td3.policy import SDE_OPTIMIZER_FILE, GSDETD3Policy


class TD3Algorithm(SACAlgorithm):
    """SB3's TD3 (the paper's TD3 + gSDE with use_sde) trained on transitions streamed by the actors."""

    name = "td3"
    model_class = TD3

    def __init__(self, settings: LearnerSettings, params: TD3Params, exploration: Exploration) -> None:
        super().__init__(settings, params, exploration)
        self.td3_params = params
        self.exploration_std = ExplorationStd(params) if params.use_sde else None

    def _new_model(self, observation_space: BoxSpace, action_space: BoxSpace) -> TD3:
        return build_td3(
            self.td3_params,
            observation_space,
            action_space,
            seed=self.settings.seed,
            device=self.settings.device,
        )

    def _load_model(self, path: Path, observation_space: BoxSpace, action_space: BoxSpace) -> TD3:
        return load_td3(path, observation_space, action_space, device=self.settings.device)

    def _export_actor(self) -> tuple[dict[str, np.ndarray], PolicyConfig]:
        assert isinstance(self._model, TD3)
        return export_td3_actor(self._model)

    def save(self, directory: Path) -> dict[str, Any]:
        state = super().save(directory)
        policy = self._policy()
        if policy.use_sde:
            th.save(policy.sde_optimizer.state_dict(), directory / SDE_OPTIMIZER_FILE)
        return state

    def restore(
        self,
        directory: Path,
        observation_space: BoxSpace,
        action_space: BoxSpace,
        state: dict[str, Any],
        num_timesteps: int,
    ) -> None:
        super().restore(directory, observation_space, action_space, state, num_timesteps)
        policy, path = self._policy(), directory / SDE_OPTIMIZER_FILE
        if policy.use_sde and path.exists():
            policy.sde_optimizer.load_state_dict(th.load(path, map_location=policy.device, weights_only=True))

    def _policy(self) -> GSDETD3Policy:
        assert self._model is not None and isinstance(self._model.policy, GSDETD3Policy)
        return self._model.policy

    def add(self, batch: TransitionBatch, position: int) -> int:
        """SAC's `add`, and with gSDE the rows the current policy chose kept for the std's step."""
        take = super().add(batch, position)
        if self.exploration_std is None or take == 0 or batch.policy_version < 0:
            return take  # warm-up rows are random actions: not the policy's distribution
        space = self._action_space
        assert space is not None
        obs, next_obs = batch.observations[:take], batch.next_observations[:take]
        if self._normalization is not None:
            obs, next_obs = (
                self._normalization.normalize_obs(obs),
                self._normalization.normalize_obs(next_obs),
            )
        self.exploration_std.add(
            batch.actor_id,
            obs,
            next_obs,
            scale_actions(batch.actions[:take], space.low, space.high),
            batch.rewards[:take],
            batch.terminated[:take],
            batch.truncated[:take],
        )
        return take

    def train(self, now: float) -> bool:
        """The std's step when a rollout's rows are in (and training has begun), then SAC's chunk."""
        model = self._model
        std = self.exploration_std
        if std is not None and model is not None and std.due():
            if self._num_timesteps <= self.params.learning_starts:
                std.clear()  # SB3 0.x trained the std only after learning_starts
            else:
                policy = self._policy()
                while std.due() and std.update(policy, model.device):
                    self._train_metrics.update(std.metrics)
                    self._train_metrics["train/sde_updates"] = float(std.updates)
        return super().train(now)
