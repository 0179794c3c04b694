"""SAC behind the learner's algorithm seam: stored batches go into SB3's replay buffer, `UpdateSchedule`
says how many gradient steps they owe, `TrainingGuard` runs them in chunks, and weights go out after
enough updates or seconds (ratio mode) or once an episode's updates are done (episodic mode).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import SAC, TD3
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import OffPolicyParams, SACParams
from steady_shared.policies.sac_actor import PolicyConfig
from steady_shared.protocol.messages import BoxSpace, TransitionBatch
from steady_shared.ratelog import RateLimitedLog

from steady_learner import checkpoint
from steady_learner.algorithm import INTERVENED_COUNTER, Algorithm
from steady_learner.common.running_normalization import RunningNormalization, from_spec
from steady_learner.common.sb3_setup import prepare_model
from steady_learner.demos import load_demos
from steady_learner.sac.demo_buffer import MixedReplayBuffer, with_demos
from steady_learner.sac.episode_steps import EpisodeSteps
from steady_learner.sac.export import export_actor
from steady_learner.sac.guard import TrainingGuard
from steady_learner.sac.health import COUNTER as HEALTH_COUNTER
from steady_learner.sac.health import EXPLOSION_FACTOR, CriticLossWatch
from steady_learner.sac.model import build_sac, load_sac, model_spaces
from steady_learner.sac.replay_buffer import extend, scale_actions
from steady_learner.sac.schedule import UpdateSchedule
from steady_learner.settings import LearnerSettings

log = logging.getLogger(__name__)

DEMO_COUNTER = "demos/transitions"
"""Demonstration transitions loaded into the replay buffer (`--demos`)."""


class SACAlgorithm(Algorithm):
    """SB3's SAC trained on transitions streamed by the actors (the base of `steady_learner.td3`'s TD3:
    the model hooks `_new_model`, `_load_model` and `_export_actor` are what differ)."""

    name = "sac"
    model_class: type[SAC] | type[TD3] = SAC
    """The SB3 class the checkpoints hold."""
    grants_credit = True
    actions_in_space = True

    def __init__(self, settings: LearnerSettings, params: OffPolicyParams, exploration: Exploration) -> None:
        super().__init__()
        self.settings = settings
        self.params = params
        self.exploration = exploration
        self.schedule = UpdateSchedule.for_run(params, settings.train_mode, settings.updates_per_step)
        self._model: SAC | TD3 | None = None
        self._normalization: RunningNormalization | None = None
        """The running statistics of ``normalize`` (None when off)."""
        self._action_space: BoxSpace | None = None
        self._num_timesteps = 0
        self._episode_steps = EpisodeSteps()
        self._open_steps = 0
        """Steps received since the last episode end (all actors): owed in episodic mode if the budget
        cuts the episodes short."""
        self._train_metrics: dict[str, float] = {}
        """The latest train/* values SB3 logged (actor_loss, critic_loss, ent_coef, std, ...)."""
        self._guard: TrainingGuard | None = None
        self._loss_watch = CriticLossWatch()
        self._health_log = RateLimitedLog(log, burst=3, interval_s=30.0)
        self._demos: dict[str, Any] | None = None
        """What `--demos` loaded (source, episodes, transitions), kept with checkpoints; None: none."""
        self._guarded_version = -2
        """Weights version when the guard last took its snapshot."""
        self._published_version = -1
        self._episode_pending_publish = False
        self._updates_since_publish = 0
        self._last_publish = 0.0

    # -- what the run is -------------------------------------------------------------------------
    @property
    def model(self) -> SAC | TD3 | None:
        return self._model

    @property
    def total_timesteps(self) -> int:
        return self.params.n_timesteps

    @property
    def num_timesteps(self) -> int:
        return self._num_timesteps

    def hyperparams(self) -> dict[str, Any]:
        return self.params.to_dict()

    def hello_fields(self) -> dict[str, Any]:
        return {
            "learning_starts": self.params.learning_starts,
            "use_sde_at_warmup": self.params.use_sde_at_warmup and self.exploration.use_sde,
            "sde_sample_freq": self.exploration.sample_freq,
            "algorithm": self.name,
            "rollout_steps": 0,
        }

    # -- model -----------------------------------------------------------------------------------
    def _new_model(self, observation_space: BoxSpace, action_space: BoxSpace) -> SAC | TD3:
        assert isinstance(self.params, SACParams)
        return build_sac(
            self.params,
            self.exploration,
            observation_space,
            action_space,
            seed=self.settings.seed,
            tensorboard_log=None,
            device=self.settings.device,
        )

    def _load_model(self, path: Path, observation_space: BoxSpace, action_space: BoxSpace) -> SAC | TD3:
        return load_sac(path, observation_space, action_space, device=self.settings.device)

    def _export_actor(self) -> tuple[dict[str, np.ndarray], PolicyConfig]:
        assert isinstance(self._model, SAC)
        return export_actor(self._model)

    def _mix_demos(self, model: SAC | TD3) -> None:
        """Give `model` a demonstration buffer sampled at the run's ratio (kept by one restored)."""
        buffer = model.replay_buffer
        ratio = self.settings.demo_ratio
        if buffer is not None and (ratio > 0 or isinstance(buffer, MixedReplayBuffer)):
            model.replay_buffer = with_demos(buffer, ratio)

    def _load_demos(self, model: SAC | TD3, observation_space: BoxSpace, action_space: BoxSpace) -> None:
        """`--demos` into the replay buffer (and the demonstration buffer, with `demo_ratio`), once per
        run: a restored run whose checkpoint holds them does not load them again."""
        source = self.settings.demos
        if source is None or (self._demos is not None and self._demos.get("source") == source):
            return
        demos = load_demos(source, observation_space, action_space)
        rows = (
            demos.observations,
            demos.next_observations,
            scale_actions(demos.actions, action_space.low, action_space.high),
            demos.rewards,
            demos.terminated,
            demos.truncated,
        )
        extend(model.replay_buffer, *rows)  # type: ignore[arg-type]
        buffer = model.replay_buffer
        if isinstance(buffer, MixedReplayBuffer):
            extend(buffer.demos, *rows)
        self._demos = {"source": source, "episodes": demos.episodes, "transitions": demos.size}
        self.count(DEMO_COUNTER, demos.size)
        log.info(
            "loaded %d demonstration transitions (%d episodes) from %s into the replay buffer%s",
            demos.size,
            demos.episodes,
            source,
            f" and the demonstration buffer (demo_ratio {self.settings.demo_ratio:g})"
            if isinstance(buffer, MixedReplayBuffer)
            else "",
        )

    def build(self, observation_space: BoxSpace, action_space: BoxSpace) -> None:
        self._model = self._new_model(observation_space, action_space)
        self._mix_demos(self._model)
        self._load_demos(self._model, observation_space, action_space)
        self._action_space = action_space
        self._normalization = from_spec(self.params.normalize, observation_space.shape)
        if self._normalization is not None:
            self._normalization.install(self._model)  # SAC.train samples the raw buffer through it
        prepare_model(self._model, self.params.n_timesteps, self.settings.run_dir)
        log.info(
            "built %s for observation %s, action %s",
            self.name.upper(),
            observation_space.shape,
            action_space.shape,
        )

    def saved_spaces(self, directory: Path) -> tuple[BoxSpace, BoxSpace]:
        return model_spaces(directory / checkpoint.MODEL, self.model_class)

    def restore(
        self,
        directory: Path,
        observation_space: BoxSpace,
        action_space: BoxSpace,
        state: dict[str, Any],
        num_timesteps: int,
    ) -> None:
        model = self._load_model(directory / checkpoint.MODEL, observation_space, action_space)
        checkpoint.restore_buffer(directory, model)
        self._mix_demos(model)
        self._demos = state.get("demos")
        self._load_demos(model, observation_space, action_space)
        self._num_timesteps = num_timesteps
        model.num_timesteps = num_timesteps
        self.schedule.owed = float(state.get("owed_updates", 0.0))
        self._episode_steps.restore(state.get("episode_steps", {}))
        normalization = from_spec(self.params.normalize, observation_space.shape)
        if normalization is not None:
            normalization.load(directory)
            normalization.install(model)  # SB3 does not save it with the model
        self._model, self._action_space, self._normalization = model, action_space, normalization
        prepare_model(model, self.params.n_timesteps, self.settings.run_dir)

    def save(self, directory: Path) -> dict[str, Any]:
        assert self._model is not None
        checkpoint.save_model(directory, self._model)
        checkpoint.save_replay_buffer(directory, self._model)
        if self._normalization is not None:
            self._normalization.save(directory)
            venv = self._model.get_env()
            assert venv is not None  # built and loaded with the spaces-only env
            self._normalization.save_vecnormalize(directory, venv)
        return {
            "owed_updates": self.schedule.owed,
            "episode_steps": self._episode_steps.to_dict(),
            "demos": self._demos,
        }

    # -- data and training -----------------------------------------------------------------------
    def add(self, batch: TransitionBatch, position: int) -> int:
        """Put the batch into the replay buffer (cut at the budget: the rest counts
        `transport/after_budget`) and tell the schedule what steps and episodes it brought."""
        model, space = self._model, self._action_space
        assert model is not None and space is not None
        room = self.params.n_timesteps - self._num_timesteps
        take = min(batch.size, max(room, 0))
        if take < batch.size:
            self.count("transport/after_budget", batch.size - take)
        if take == 0:
            return 0
        low, high = space.low, space.high
        episode_lengths = self._episode_steps.lengths(batch, take)
        buffer_actions = scale_actions(batch.actions[:take], low, high)
        extend(
            model.replay_buffer,  # type: ignore[arg-type]
            batch.observations[:take],
            batch.next_observations[:take],
            buffer_actions,
            batch.rewards[:take],
            batch.terminated[:take],
            batch.truncated[:take],
        )
        if batch.intervened is not None:
            self._add_interventions(model, batch, take, buffer_actions)
        if self._normalization is not None:  # the statistics of exactly the (raw) rows stored
            self._normalization.add_transitions(
                batch.actor_id,
                batch.observations[:take],
                batch.rewards[:take],
                batch.terminated[:take] | batch.truncated[:take],
                batch.incarnation,
            )
        before = self._num_timesteps
        self._num_timesteps += take
        model.num_timesteps = self._num_timesteps
        self.schedule.on_steps(before, self._num_timesteps)
        ends = np.flatnonzero(batch.terminated[:take] | batch.truncated[:take])
        ended = episode_lengths[: len(ends)]
        for length, end in zip(ended, ends, strict=False):
            # the step count when this episode ended (SB3 checks learning_starts there)
            self.schedule.on_episode(length, before + int(end) + 1)
            self._episode_pending_publish = True
        self._open_steps = max(0, self._open_steps + take - sum(ended))
        if self._num_timesteps >= self.params.n_timesteps and self._open_steps:
            # the budget cut episodes short: train on their steps as if they had ended, so the
            # final weights (which the final evaluation scores) have every gradient step
            self.schedule.on_episode(self._open_steps, self._num_timesteps)
            self._open_steps = 0
            self._episode_pending_publish = True
        return take

    def _add_interventions(
        self, model: SAC | TD3, batch: TransitionBatch, take: int, buffer_actions: np.ndarray
    ) -> None:
        """Count the batch's intervened rows among the `take` stored, and copy them to the
        demonstration buffer when the run has one."""
        rows = np.flatnonzero(batch.intervened_mask[:take])
        if not rows.size:
            return
        self.count(INTERVENED_COUNTER, int(rows.size))
        buffer = model.replay_buffer
        if isinstance(buffer, MixedReplayBuffer):
            extend(
                buffer.demos,
                batch.observations[rows],
                batch.next_observations[rows],
                buffer_actions[rows],
                batch.rewards[rows],
                batch.terminated[rows],
                batch.truncated[rows],
            )

    def train(self, now: float) -> bool:
        """Up to `train_chunk` of the gradient steps owed, through the guard."""
        model = self._model
        assert model is not None
        if model.replay_buffer is None or model.replay_buffer.size() == 0:
            return False
        steps = self.schedule.take(self.settings.train_chunk)
        if steps == 0:
            return False
        model._update_current_progress_remaining(self._num_timesteps, self.params.n_timesteps)
        guard = self._training_guard(model)
        if not guard.train(steps, self.params.batch_size):
            # non-finite values: the guard put the last published state back (and logged why)
            self._train_metrics["learner/nonfinite_updates"] = float(guard.bad_updates)
            self._train_metrics["learner/rollbacks"] = float(guard.bad_chunks)
            return True
        # SB3's train() logs its losses, entropy coefficient and std into the logger, which the next
        # dump clears: keep the latest values for the status messages
        for name, value in model.logger.name_to_value.items():
            if name.startswith("train/") and isinstance(value, int | float) and not isinstance(value, bool):
                self._train_metrics[name] = float(value)
        self._watch_critic_loss(model.logger.name_to_value.get("train/critic_loss"))
        self._updates_since_publish += steps
        return True

    def _watch_critic_loss(self, loss: object) -> None:
        if not isinstance(loss, int | float) or not self._loss_watch.observe(float(loss)):
            return
        self.count(HEALTH_COUNTER, 1)
        self._health_log.warning(
            "critic_loss",
            f"critic loss {float(loss):.3g} is more than {EXPLOSION_FACTOR:g} times its usual "
            f"{self._loss_watch.typical:.3g} ({self._loss_watch.explosions} chunk(s) so far): the data "
            "may be poisoned or the learning rate too high",
        )

    def _training_guard(self, model: SAC | TD3) -> TrainingGuard:
        """The guard of this model, with a fresh snapshot after each publish: the state it restores is
        one the actors already have."""
        if self._guard is None or self._guard.model is not model:
            self._guard = TrainingGuard(model)
            self._guarded_version = self._published_version
        elif self._guarded_version != self._published_version:
            self._guard.snapshot()
            self._guarded_version = self._published_version
        return self._guard

    def budget_reached(self) -> bool:
        return self._num_timesteps >= self.params.n_timesteps

    def work_left(self) -> bool:
        return self.schedule.owed >= 1

    def caught_up(self) -> bool:
        """Every gradient step owed is done, and the weights with them are published."""
        return self.schedule.owed < 1 and self._updates_since_publish == 0

    def publish_due(self, now: float) -> bool:
        """ratio mode: once the gradient steps owed are done (actors may be waiting for the credit),
        after `publish_every_updates` gradient steps, or `publish_every_s` with at least one;
        episodic mode: once an episode ended and its gradient steps are done."""
        if self.settings.train_mode == "episodic":
            return self._episode_pending_publish and self.schedule.owed < 1
        if self._updates_since_publish == 0:
            return False
        return (
            self.schedule.owed < 1
            or self._updates_since_publish >= self.settings.publish_every_updates
            or now - self._last_publish >= self.settings.publish_every_s
        )

    def export(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays, config = self._export_actor()
        if self._normalization is None:
            return arrays, config.to_dict()
        self._normalization.freeze()  # the statistics this version's actors normalize with
        return self._normalization.attach(arrays, config.to_dict())

    def on_published(self, version: int, now: float) -> None:
        self._published_version = version
        self._updates_since_publish = 0
        self._episode_pending_publish = False
        self._last_publish = now

    def metrics(self) -> dict[str, float]:
        """Training metrics, with the update-to-data ratio achieved beside the one the
        hyperparameters' schedule asks for (both per env step past learning_starts)."""
        done = int(self._model._n_updates) if self._model is not None else 0
        past = max(0, self._num_timesteps - self.params.learning_starts)
        due = done + self.schedule.owed + self.schedule.held
        return {
            "learner/owed_updates": float(self.schedule.owed + self.schedule.held),
            "train/updates_per_step": done / past if past else 0.0,
            "train/scheduled_updates_per_step": due / past if past else 0.0,
            **self._train_metrics,
        }
