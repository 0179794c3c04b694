"""PPO and A2C behind the learner's algorithm seam: synchronous rounds of the workers' rollouts.

Each weights version v opens a round: `fragments.FragmentCollector` gathers every training worker's
``n_steps`` transitions collected with v. When the round is ready (all ``n_envs`` workers, or the
straggler deadline with at least ``min_workers``) it is trained on once, as SB3's ``learn()`` does
after ``collect_rollouts``: the K fragments fill a RolloutBuffer of K columns (`rollout_buffer`),
``num_timesteps += K * n_steps``, the progress (learning-rate and clip schedules) is updated and
``model.train()`` runs once, behind `on_policy_guard.OnPolicyGuard`. Then v+1 is published and the
next round opens.

The SB3 model is built with ``n_envs`` spaces-only environments (so SB3's own checks of ``n_steps *
n_envs`` against ``batch_size`` see the run's worker count); each round's buffer is allocated with
the K columns of the fragments present, which is ``n_envs`` unless stragglers were left out.

With ``normalize``, `normalization.RunningNormalization` keeps VecNormalize's statistics: a round's
observations are normalized with the frozen statistics shipped with v (those the workers acted on),
its rewards step by step with the running return statistics; then the observation statistics are
updated with the round's raw observations and frozen again for v+1.

A checkpoint holds the model zip, the normalization state, each worker's last episode flag and the
transitions the collector held then. A restarted learner counts those in
``rollout/dropped_transitions`` (their batches are behind the checkpoint, never replayed) and publishes
its weights as a new version: fragments of earlier versions (including those replayed from the
write-ahead log) are stale.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.vec_env import DummyVecEnv
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.protocol.messages import BoxSpace, TransitionBatch

from steady_learner import checkpoint
from steady_learner.algorithm import INTERVENED_COUNTER, Algorithm
from steady_learner.common.params import sb3_kwargs
from steady_learner.common.running_normalization import RunningNormalization
from steady_learner.common.sb3_setup import prepare_model
from steady_learner.common.spaces import spaces_env
from steady_learner.on_policy.export import export_actor_critic
from steady_learner.on_policy.fragments import FragmentCollector, Round
from steady_learner.on_policy.guard import OnPolicyGuard
from steady_learner.on_policy.policy_steps import policy_steps
from steady_learner.on_policy.rollout_buffer import fill_rollout_buffer, normalize_round, stack_round
from steady_learner.on_policy.round_timing import RoundTiming
from steady_learner.settings import LearnerSettings

__all__ = ["OnPolicyAlgorithm"]

log = logging.getLogger(__name__)

Model = PPO | A2C


def _spaces_vec_env(observation_space: BoxSpace, action_space: BoxSpace, n_envs: int) -> DummyVecEnv:
    """``n_envs`` spaces-only environments (never stepped: the workers step theirs)."""
    return DummyVecEnv([lambda: spaces_env(observation_space, action_space)] * n_envs)


class OnPolicyAlgorithm(Algorithm):
    """SB3's PPO or A2C trained on synchronous rollout rounds of the run's workers."""

    actions_in_space = False

    def __init__(
        self,
        settings: LearnerSettings,
        params: PPOParams | A2CParams,
        exploration: Exploration,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        if not isinstance(params, PPOParams | A2CParams):
            raise ValueError(f"expected PPO or A2C hyperparameters, got {type(params).__name__}")
        self.name = "ppo" if isinstance(params, PPOParams) else "a2c"
        self.settings = settings
        self.params = params
        self.exploration = exploration
        self._clock = clock
        if settings.min_workers > params.n_envs:
            raise ValueError(
                f"min_workers {settings.min_workers} exceeds the run's {params.n_envs} workers (n_envs)"
            )
        self.collector = FragmentCollector(
            rollout_steps=params.n_steps,
            n_workers=params.n_envs,
            min_workers=settings.min_workers,
            rollout_timeout_s=settings.rollout_timeout_s,
        )
        self._model: Model | None = None
        self._guard: OnPolicyGuard | None = None
        self._normalization: RunningNormalization | None = None
        self._num_timesteps = 0
        self._rounds = 0
        self._publish_pending = False
        self._incarnations: dict[str, int] = {}
        """Each worker's incarnation in its last trained round (a new one restarts its return)."""
        self._forwarded: Counter[str] = Counter()
        self._train_metrics: dict[str, float] = {}
        self._round_opened = 0.0
        """When the current round's version was published (the `now` of `on_published`)."""
        self.timing = RoundTiming()

    # -- what the run is -------------------------------------------------------------------------
    @property
    def model(self) -> Model | None:
        return self._model

    @property
    def total_timesteps(self) -> int:
        return self.params.n_timesteps

    @property
    def num_timesteps(self) -> int:
        return self._num_timesteps

    @property
    def normalization(self) -> RunningNormalization | None:
        """The running statistics (None without ``normalize``)."""
        return self._normalization

    def hyperparams(self) -> dict[str, Any]:
        return self.params.to_dict()

    def hello_fields(self) -> dict[str, Any]:
        return {
            "learning_starts": 0,
            "use_sde_at_warmup": False,
            "sde_sample_freq": self.params.sde_sample_freq,
            "algorithm": self.name,
            "rollout_steps": self.params.n_steps,
        }

    # -- model -----------------------------------------------------------------------------------
    def _model_class(self) -> type[Model]:
        return PPO if self.name == "ppo" else A2C

    def _make_normalization(self, observation_space: BoxSpace) -> RunningNormalization | None:
        spec = self.params.normalize
        if spec is None:
            return None
        if len(observation_space.shape) != 1:
            raise ValueError(f"normalize needs flat observations, got shape {observation_space.shape}")
        return RunningNormalization(
            observation_space.shape[0],
            norm_obs=spec.norm_obs,
            norm_reward=spec.norm_reward,
            clip_obs=spec.clip_obs,
            clip_reward=spec.clip_reward,
            gamma=spec.gamma,
            epsilon=spec.epsilon,
        )

    def build(self, observation_space: BoxSpace, action_space: BoxSpace) -> None:
        env = _spaces_vec_env(observation_space, action_space, self.params.n_envs)
        model = self._model_class()(
            "MlpPolicy",
            env,
            seed=self.settings.seed,
            device=self.settings.device,
            verbose=0,
            **sb3_kwargs(self.params),
        )
        export_actor_critic(model)  # refuse at once what the robots' numpy policy cannot reproduce
        self._normalization = self._make_normalization(observation_space)
        self._install(model)
        log.info(
            "built %s for observation %s, action %s: %d workers x %d steps per round",
            self.name.upper(),
            observation_space.shape,
            action_space.shape,
            self.params.n_envs,
            self.params.n_steps,
        )

    def _install(self, model: Model) -> None:
        model.num_timesteps = self._num_timesteps
        prepare_model(model, self.params.n_timesteps, self.settings.run_dir)
        self._model = model
        self._guard = OnPolicyGuard(model)

    def saved_spaces(self, directory: Path) -> tuple[BoxSpace, BoxSpace]:
        model = self._model_class().load(directory / checkpoint.MODEL, device="cpu")
        obs, act = model.observation_space, model.action_space
        if not isinstance(obs, gym.spaces.Box) or not isinstance(act, gym.spaces.Box):
            raise ValueError(
                f"{directory / checkpoint.MODEL}: only Box observation and action spaces are supported"
            )
        return BoxSpace.of(obs.low, obs.high), BoxSpace.of(act.low, act.high)

    def restore(
        self,
        directory: Path,
        observation_space: BoxSpace,
        action_space: BoxSpace,
        state: dict[str, Any],
        num_timesteps: int,
    ) -> None:
        env = _spaces_vec_env(observation_space, action_space, self.params.n_envs)
        model = self._model_class().load(directory / checkpoint.MODEL, env=env, device=self.settings.device)
        normalization = self._make_normalization(observation_space)
        if normalization is not None:
            normalization.load(directory)
        self.collector.restore(state.get("episode_flags", {}))
        self.collector.count_lost(state.get("held_transitions", {}))
        self._rounds = int(state.get("rounds", 0))
        self._incarnations = {str(a): int(i) for a, i in state.get("incarnations", {}).items()}
        self._num_timesteps = num_timesteps
        self._normalization = normalization
        self._install(model)
        self._forward_counters()
        log.info("restored %s at %d steps after %d rounds", self.name.upper(), num_timesteps, self._rounds)

    def save(self, directory: Path) -> dict[str, Any]:
        assert self._model is not None
        checkpoint.save_model(directory, self._model)
        if self._normalization is not None:
            self._normalization.save(directory)
            venv = self._model.get_env()
            assert venv is not None  # built and loaded with the spaces-only env
            self._normalization.save_vecnormalize(directory, venv)
        return {
            "episode_flags": self.collector.state(),
            "rounds": self._rounds,
            "incarnations": dict(self._incarnations),
            "held_transitions": self.collector.held_transitions(),
        }

    # -- data and training -----------------------------------------------------------------------
    def add(self, batch: TransitionBatch, position: int) -> int:
        """Into the fragment collector (a batch of another version is counted stale there); past the
        budget nothing is trained any more: counted `transport/after_budget`."""
        if self.budget_reached():
            self.count("transport/after_budget", batch.size)
            return 0
        stale = self.collector.counters["rollout/stale"]
        self.collector.add(batch, self._clock())
        self._forward_counters()
        return 0 if self.collector.counters["rollout/stale"] > stale else batch.size

    def _forward_counters(self) -> None:
        for name, value in list(self.collector.counters.items()):
            delta = value - self._forwarded.get(name, 0)
            if delta or name not in self._forwarded:  # a new name goes out at 0 too: known, none yet
                self.count(name, delta)
                self._forwarded[name] = value

    def train(self, now: float) -> bool:
        """Train on the round of the current version once it is ready (see the module docstring)."""
        model, guard = self._model, self._guard
        assert model is not None and guard is not None
        if self._publish_pending or self.budget_reached() or not self.collector.round_ready(now):
            return False
        taken = self.collector.take_round()
        self._forward_counters()
        arrays = stack_round(taken.fragments)
        norm = self._normalization
        if norm is not None:
            for fragment in taken.fragments:
                if fragment.incarnation != self._incarnations.get(fragment.actor_id, fragment.incarnation):
                    norm.reset_returns(fragment.actor_id)  # restarted: its env was reset mid-episode
            arrays = normalize_round(arrays, [f.actor_id for f in taken.fragments], norm)
        model.rollout_buffer = fill_rollout_buffer(model, arrays)
        self._num_timesteps += arrays.n_steps * arrays.n_envs
        model.num_timesteps = self._num_timesteps
        model._update_current_progress_remaining(self._num_timesteps, self.params.n_timesteps)
        if intervened := int(np.count_nonzero(arrays.intervened)):
            self.count(INTERVENED_COUNTER, intervened)
        if policy_steps(model.rollout_buffer):
            finite = guard.train()
        else:  # a person commanded every step: nothing of the policy's to train on, the round goes on
            log.warning("round %d: every step was intervened, nothing to train on", self._rounds + 1)
            finite = True
        self._rounds += 1
        self._incarnations.update({f.actor_id: f.incarnation for f in taken.fragments})
        self._record_metrics(taken, finite)
        self._train_metrics["rollout/last_round_s"] = max(0.0, now - self._round_opened)
        self.timing.trained(self._round_opened, now, self._clock())
        self._publish_pending = True
        return True

    def _record_metrics(self, taken: Round, finite: bool) -> None:
        model = self._model
        assert model is not None and self._guard is not None
        if finite:
            for name, value in model.logger.name_to_value.items():
                numeric = isinstance(value, int | float | np.floating | np.integer) and not isinstance(
                    value, bool
                )
                if name.startswith("train/") and numeric:
                    self._train_metrics[name] = float(value)
        self._train_metrics["learner/rollbacks"] = float(self._guard.rollbacks)
        self._train_metrics["rollout/rounds"] = float(self._rounds)
        self._train_metrics["rollout/last_round_workers"] = float(len(taken.fragments))
        self._train_metrics["rollout/last_round_stragglers"] = float(taken.stragglers)

    def budget_reached(self) -> bool:
        return self._num_timesteps >= self.params.n_timesteps

    def work_left(self) -> bool:
        """Never: a round is trained as soon as it is ready, and an unfinished one is not owed."""
        return False

    def publish_due(self, now: float) -> bool:
        return self._publish_pending

    def export(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        assert self._model is not None
        arrays, config = export_actor_critic(self._model)
        if self._normalization is None:
            return arrays, config.to_dict()
        return self._normalization.attach(arrays, config.to_dict())

    def on_published(self, version: int, now: float) -> None:
        """Version `version` went out: its round opens (everything older is stale from now)."""
        self._publish_pending = False
        self.timing.published(now)
        self._round_opened = now
        self.collector.open_round(version)

    def metrics(self) -> dict[str, float]:
        waiting = self.collector.version is not None
        return {
            **self._train_metrics,
            **self.timing.metrics(),
            "rollout/complete_workers": float(len(self.collector.complete_workers()) if waiting else 0),
            "rollout/open_fragments": float(self.collector.open_fragments()),
            "rollout/held_transitions": float(sum(self.collector.held_transitions().values())),
        }
