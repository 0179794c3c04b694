"""What the SAC control loop (`loop.py`) and the on-policy worker (`rollout_loop.py`) share: their
settings, and `LoopBase`, which holds the env, the link, the safe action, the rate keeper, the batch
being filled and the episode's continuity meter, installs weights, cuts batches (one policy version
each, a partial batch once its first transition is `flush_interval_s` old), asks the intervention
source (if any) at every training step, sends episode reports and writes the common part of the
summary.

Interventions (`steady_actor.intervention`): a training step whose source returns an action applies
it instead of the policy's (clipped into the bounds) and records it as that transition's action,
flagged intervened when the learner takes the flag (`HelloReply.takes_interventions`); the step
is left out of the continuity cost and counted in the episode's `intervened_steps`. A source that
raises or returns a non-finite or misshapen action is unsafe input: the safe action is held and
the episode ends. Evaluation episodes are the policy's own: the source is not asked."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from steady_shared.continuity import ContinuityMeter
from steady_shared.finite import all_finite
from steady_shared.params.run import BARRIERS
from steady_shared.policies.actor_critic import ActorCriticPolicy
from steady_shared.policies.obs_normalization import ObsNormalizer
from steady_shared.policies.sac_actor import SACActorPolicy
from steady_shared.protocol.messages import ROLES, EpisodeReport, HelloReply, PolicyWeights

from steady_actor.control.realtime import RealtimeSettings
from steady_actor.control.safety import SafeHold
from steady_actor.control.timing import RateKeeper, TickStats
from steady_actor.intervention import source as intervention_source
from steady_actor.intervention.source import InterventionSource
from steady_actor.recorder import EpisodeRecorder
from steady_actor.transport.batching import BatchBuilder, Transition
from steady_actor.transport.link import ActorLink
from steady_actor.video import EvaluationVideos

log = logging.getLogger(__name__)

SWAP_POINTS = ("immediate", "resample", "episode")

VERSIONS_KEPT = 1000
"""The summary lists the most recent this many installed weights versions (memory stays bounded)."""


@dataclass(frozen=True)
class LoopSettings:
    """How the control loop runs (the SAC loop and the on-policy worker alike)."""

    control_hz: float = 0.0
    """Steps per second; 0 = as fast as the env goes (simulation)."""
    batch_size: int = 64
    """Transitions per batch sent to the learner."""
    flush_interval_s: float = 0.05
    """Send a partial batch once its first transition is this old."""
    swap_at: str = "resample"
    """When new weights take effect: immediate, resample or episode."""
    sde_sample_freq: int | None = None
    """Noise resample interval n (-1: once per episode); None: the run's setting."""
    max_steps: int = 0
    """Stop after this many training steps (0: until told to stop)."""
    max_episodes: int = 0
    """Stop after this many training episodes (0: until told to stop)."""
    eval_every_episodes: int = 0
    """Run deterministic evaluation episodes after every this many training episodes (0: never)."""
    eval_episodes: int = 5
    role: str = "train"
    """train: explore and send transitions; eval: only evaluate the run's weights (never sends data)."""
    eval_between_episodes: bool = False
    """A training actor that also runs the run's step-based evaluations between its episodes."""
    eval_every_steps: int | None = None
    """Evaluation interval in run steps; None: the run's (from the learner's hello reply)."""
    noise_seed: int | None = None
    """Seed of the exploration noise stream; None: `seed`."""
    sync_at_reset: bool = False
    """At each episode end, wait for weights trained on this actor's steps (the paper's episodic
    protocol, where the robot waits while the learner trains). Bounded by sync_timeout_s."""
    sync_timeout_s: float = 60.0
    seed: int = 0
    realtime: RealtimeSettings = field(default_factory=RealtimeSettings)
    """Optional SCHED_FIFO priority and CPU pin for the control-loop thread."""
    barrier: str = "hold"
    """PPO/A2C: hold (do not step) or discard (step, send nothing) while waiting for new weights."""

    def __post_init__(self) -> None:
        if self.barrier not in BARRIERS:
            raise ValueError(f"barrier must be one of {', '.join(BARRIERS)}, got {self.barrier!r}")
        if self.swap_at not in SWAP_POINTS:
            raise ValueError(f"swap_at must be one of {', '.join(SWAP_POINTS)}, got {self.swap_at!r}")
        if self.control_hz < 0:
            raise ValueError(f"control_hz must be >= 0, got {self.control_hz}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.flush_interval_s <= 0:
            raise ValueError(f"flush_interval_s must be > 0, got {self.flush_interval_s}")
        for name in ("max_steps", "max_episodes", "eval_every_episodes"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.eval_episodes < 1:
            raise ValueError(f"eval_episodes must be >= 1, got {self.eval_episodes}")
        if self.role not in ROLES:
            raise ValueError(f"role must be one of {', '.join(sorted(ROLES))}, got {self.role!r}")
        if self.eval_every_steps is not None and self.eval_every_steps < 0:
            raise ValueError(f"eval_every_steps must be >= 0, got {self.eval_every_steps}")


class NoiseStream(Protocol):
    """The counts of a loop's exploration noise that reports and summaries carry."""

    noise_seed: int
    resamples: int


class LoopBase:
    """The state and the steps both control loops share (see the module docstring)."""

    noise: NoiseStream
    """The loop's exploration noise (set by the subclass)."""

    def __init__(
        self,
        env: gym.Env[Any, Any],
        link: ActorLink,
        reply: HelloReply,
        settings: LoopSettings,
        stop: threading.Event,
        intervention: InterventionSource | None = None,
        recorder: EpisodeRecorder | None = None,
        video: EvaluationVideos | None = None,
    ) -> None:
        """Build the shared state, then the subclass's own (`_configure`)."""
        action_space, obs_space = env.action_space, env.observation_space
        assert isinstance(action_space, gym.spaces.Box) and action_space.shape is not None
        assert obs_space.shape is not None
        self.env = env
        self.link = link
        self.settings = settings
        self.stop = stop
        self.low = action_space.low.astype(np.float32)
        self.high = action_space.high.astype(np.float32)
        self.safety = SafeHold(env, link, self.low, self.high)
        self.rate = RateKeeper(settings.control_hz)
        self.episode_ticks = TickStats()
        self.run_ticks = TickStats()
        self.batch = BatchBuilder(
            reply.run_id, link.hello.actor_id, obs_space.shape, action_space.shape, settings.batch_size
        )
        self.meter = ContinuityMeter(self.low, self.high)
        self.intervention = intervention
        self.recorder = recorder
        """Writes every episode to a Minari dataset (`steady-actor --record`), or None."""
        self.video = video
        """Renders the evaluation episodes to MP4 (`steady-actor --video-dir`), or None."""
        self._rendering = False
        self.batch.flags_interventions = reply.takes_interventions
        if intervention is not None and not reply.takes_interventions:
            log.warning(
                "this learner does not store interventions (it speaks an older protocol): intervened "
                "steps are sent as ordinary ones"
            )
        self._intervened = 0
        """Steps of the current episode the intervention source commanded."""
        self.intervened_steps = 0
        self.takeovers = 0
        """Times the source took over from the policy (a step intervened after one that was not)."""
        self._was_intervened = False
        self.weights: PolicyWeights | None = None
        self.normalizer: ObsNormalizer | None = None
        self.versions_installed: deque[int] = deque(maxlen=VERSIONS_KEPT)
        self.weights_installed = 0
        self.steps_total = 0
        self.episodes = 0
        self.report_seq = 0
        self._batch_started = 0.0
        self._primary = 0.0
        self._penalty = 0.0
        self._reset_seed: int | None = settings.seed
        self._ticking_s = 0.0
        self._tick_intervals = 0
        """Tick intervals and their total time inside training episodes (resets excluded): the
        whole-run achieved rate."""
        self.eval_every_steps = (
            settings.eval_every_steps if settings.eval_every_steps is not None else reply.eval_every_steps
        )
        self.eval_episodes_per_point = reply.eval_episodes
        self._next_eval_point = self.eval_every_steps
        self.evaluations_run = 0
        self._configure(reply)

    def _configure(self, reply: HelloReply) -> None:
        """The subclass's own state for the run `reply` describes (ValueError: it cannot run it)."""
        raise NotImplementedError

    def _install(self) -> None:
        """Install the newest weights the link holds, if any (the loop's own way)."""
        raise NotImplementedError

    def _can_evaluate(self) -> bool:
        """Whether there is a policy to evaluate."""
        raise NotImplementedError

    def _evaluation_episode(self, point: int) -> None:
        """One deterministic episode with the installed weights, reported for evaluation `point`."""
        raise NotImplementedError

    def _halted(self) -> bool:
        """A stop or an estop (command or signal): nothing more runs."""
        return self.stop.is_set() or self.link.stop_requested.is_set()

    def _stopping(self) -> bool:
        """Training ends: halted, or the learner asked for the run's final evaluation."""
        return self._halted() or self.link.final_eval_requested.is_set()

    def _final_evaluation(self) -> None:
        """The learner's `evaluate` command: wait for the final weights it names (it sends their
        version once it has paid every gradient step owed), then run its episodes with them,
        reported for the step count those weights were trained on. A stop or estop ends it."""
        link = self.link
        if not link.final_eval_requested.is_set() or link.estop.is_set():
            return
        log.info("final evaluation requested: waiting for the final weights")
        while not self._halted():
            command = link.final_eval
            assert command is not None
            if command.weights_version >= 0:
                self._install()
                if self.weights is not None and self.weights.version >= command.weights_version:
                    break
            time.sleep(0.01)
        else:
            return
        command = link.final_eval
        assert command is not None and self.weights is not None
        point = self.weights.num_timesteps
        log.info(
            "final evaluation of weights v%d (%d steps): %d episodes",
            self.weights.version,
            point,
            command.episodes,
        )
        for _ in range(command.episodes):
            if self._halted() or not self._can_evaluate():
                return
            self._evaluation_episode(point)
        self.evaluations_run += 1

    def _evaluation_loop(self) -> None:
        """Role eval: evaluate the newest weights each time they pass the next evaluation point."""
        if not self.eval_every_steps:
            raise ValueError("an evaluation actor needs the run (or --eval-every-steps) to set an interval")
        while not self._stopping():
            self._wait_while_paused()
            self._install()
            if self.weights is not None and self.weights.num_timesteps >= self._next_eval_point:
                self._evaluate_point(self.weights.num_timesteps)
            else:
                time.sleep(0.005)

    def _evaluate_point(self, steps: int) -> None:
        """`eval_episodes` deterministic episodes with the current weights, tagged with the newest
        evaluation point at or below `steps` (points passed in between are skipped)."""
        every = self.eval_every_steps
        point = (steps // every) * every
        for _ in range(self.eval_episodes_per_point):
            if self._stopping() or not self._can_evaluate():
                return
            self._evaluation_episode(point)
        self._next_eval_point = point + every
        self.evaluations_run += 1

    def _take_weights(self) -> SACActorPolicy | ActorCriticPolicy | None:
        """Install the newest weights the link holds (with their normalizer) and return their policy;
        None when there are none."""
        ready = self.link.take_weights()
        if ready is None:
            return None
        self.weights, self.normalizer = ready.weights, ready.normalizer
        self.versions_installed.append(ready.weights.version)
        self.weights_installed += 1
        return ready.policy

    def _reset_env(self, *, deterministic: bool = False) -> np.ndarray | None:
        """Reset the env for a new episode and restart the episode's meter, ticks and reward parts;
        None when the reset observation is not finite (the safe action is held, and the caller
        retries after a short sleep rather than spinning)."""
        seed = self._reset_seed
        obs, _ = self.env.reset(seed=seed)
        self._reset_seed = None
        obs = np.asarray(obs, dtype=np.float32)
        if not all_finite(obs):
            self.safety.unsafe_input("the reset observation is not finite")
            time.sleep(0.1)
            return None
        self.meter.reset()
        self._primary = self._penalty = 0.0
        self._intervened = 0
        self._was_intervened = False
        if self.intervention is not None:
            intervention_source.start_episode(self.intervention)
        if self.recorder is not None:
            self.recorder.begin(obs, deterministic=deterministic, seed=seed)
        self._rendering = deterministic and self.video is not None
        if self._rendering:
            assert self.video is not None
            self.video.begin()
            self.video.frame(self.env)
        self.episode_ticks.reset()
        self.rate.restart()  # the reset's duration is not part of the schedule
        return obs

    def _tick(self) -> float:
        """Wait for the next tick of the schedule and count it (episode and run); its time."""
        lateness = self.rate.wait()
        now = time.perf_counter()
        self.episode_ticks.add(now, lateness)
        self.run_ticks.add(now, lateness)
        return now

    def _override(self, obs: np.ndarray, index: int) -> tuple[np.ndarray | None, bool]:
        """Ask the intervention source about training step `index` of the episode: (its action in
        env units, clipped into the bounds, or None to let the policy act; False when what it did
        is unsafe input, the safe action then held)."""
        source = self.intervention
        if source is None:
            return None, True
        try:
            chosen = source.action(obs, index)
        except Exception as error:  # the source is the user's code: its failure holds the robot
            self.safety.unsafe_input(f"the intervention source failed at step {index}: {error!r}")
            return None, False
        if chosen is None:
            self._was_intervened = False
            return None, True
        try:
            action = intervention_source.checked_command(chosen, self.low, self.high)
        except ValueError as error:
            self.safety.unsafe_input(f"step {index}: {error}")
            return None, False
        self._intervened += 1
        self.intervened_steps += 1
        if not self._was_intervened:
            self.takeovers += 1
        self._was_intervened = True
        return action, True

    def _env_step(
        self, action: np.ndarray, index: int, *, intervened: bool = False
    ) -> tuple[np.ndarray, float, bool, bool] | None:
        """Step the env with `action` (env units): next observation, reward, terminated, truncated,
        with the continuity meter (which leaves an `intervened` step out) and the reward parts
        updated. None when the env returned a non-finite observation or reward (the safe action is
        then held, see `SafeHold`)."""
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        next_obs = np.asarray(next_obs, dtype=np.float32)
        reward = float(reward)
        if not (all_finite(next_obs) and math.isfinite(reward)):
            self.safety.unsafe_input(f"step {index} returned a non-finite observation or reward")
            return None
        self._account_step(action, reward, info, intervened=intervened)
        if self.recorder is not None:
            self.recorder.step(
                action, reward, next_obs, bool(terminated), bool(truncated), intervened=intervened
            )
        if self._rendering:
            assert self.video is not None
            self.video.frame(self.env)
        return next_obs, reward, bool(terminated), bool(truncated)

    def _account_step(
        self, action: np.ndarray, reward: float, info: Any, *, intervened: bool = False
    ) -> None:
        """A finite step the episode counts: the continuity meter takes the env action (an
        intervened one only breaks its sequence), and the reward parts (a wrapper's
        ``reward_primary`` / ``reward_penalty``, else all primary)."""
        parts = info if isinstance(info, dict) else {}
        self.meter.update(action, intervened=intervened)
        self._primary += float(parts.get("reward_primary", reward))
        self._penalty += float(parts.get("reward_penalty", 0.0))

    def _count_episode_ticks(self) -> None:
        """Add the ended training episode's tick intervals to the whole-run achieved rate."""
        self._tick_intervals += max(self.episode_ticks.count - 1, 0)
        self._ticking_s += self.episode_ticks.span_s()

    def _policy_input(self, obs: np.ndarray) -> np.ndarray:
        """What the policy sees: `obs` through the installed weights' normalizer, if any."""
        return obs if self.normalizer is None else self.normalizer(obs)

    def _record(self, step: Transition, now: float, version: int, *, intervened: bool = False) -> None:
        """Add one transition of policy `version`, cutting the batch on a version change, when full
        and when its first transition is `flush_interval_s` old."""
        batch = self.batch
        if len(batch) and batch.policy_version != version:
            self.link.send(batch.take())
        if not len(batch):
            self._batch_started = now
        batch.add(*step, version, intervened)
        if batch.full or now - self._batch_started >= self.settings.flush_interval_s:
            self.link.send(batch.take())

    def _flush(self) -> None:
        """Send the partial batch at once (an episode or a rollout ended)."""
        if len(self.batch):
            self.link.send(self.batch.take())

    def _send_report(
        self,
        *,
        deterministic: bool,
        length: int,
        episode_return: float,
        policy_version: int,
        weights_timesteps: int,
        eval_at_step: int = 0,
        cut: bool = False,
        lead_wait_s: float = 0.0,
        lead_steps: int = 0,
    ) -> None:
        """Send the EpisodeReport of the episode that just ended (the meter, ticks and reward parts
        hold its values)."""
        report = EpisodeReport(
            run_id=self.batch.run_id,
            actor_id=self.batch.actor_id,
            seq=self.report_seq,
            policy_version=policy_version,
            episode=self.episodes,
            steps_total=self.steps_total,
            length=length,
            episode_return=episode_return,
            continuity_cost=self.meter.value,
            deterministic=deterministic,
            achieved_hz=self.episode_ticks.achieved_hz(),
            jitter_p99_ms=self.episode_ticks.jitter_p99_ms() if self.settings.control_hz > 0 else 0.0,
            dropped_batches=self.link.dropped_batches,
            mean_abs_action_diff=self.meter.mean_abs_diff,
            reward_primary=self._primary,
            reward_penalty=self._penalty,
            noise_seed=self.noise.noise_seed,
            noise_resamples=self.noise.resamples,
            weights_timesteps=weights_timesteps,
            eval_at_step=eval_at_step,
            cut=cut,
            lead_wait_s=lead_wait_s,
            lead_steps=lead_steps,
            intervened_steps=0 if deterministic else self._intervened,
        )
        self.report_seq += 1
        self.link.send(report)
        if self.recorder is not None:
            self.recorder.end(cut=cut)
        if deterministic and self.video is not None:
            self.video.end(eval_at_step)
        log.info(
            "%s episode %d%s: return %.2f, length %d%s, continuity cost %.3f, %.1f Hz",
            "eval" if deterministic else "train",
            self.episodes,
            " (cut short)" if cut else "",
            episode_return,
            length,
            f" ({report.intervened_steps} intervened)" if report.intervened_steps else "",
            report.continuity_cost,
            report.achieved_hz,
        )

    def _wait_while_paused(self) -> None:
        while self.link.paused.is_set() and not self._stopping():
            time.sleep(0.01)

    def summary(self) -> dict[str, Any]:
        """What both loops report at the end of a run."""
        ticks = self.run_ticks
        return {
            "steps_total": self.steps_total,
            "episodes": self.episodes,
            "batches_created": self.batch.next_seq,
            "weights_version": self.weights.version if self.weights is not None else -1,
            "weights_versions_installed": list(self.versions_installed),
            "weights_installed": self.weights_installed,
            "non_finite_episodes": self.safety.non_finite_episodes,
            "role": self.settings.role,
            "noise_seed": self.noise.noise_seed,
            "noise_resamples": self.noise.resamples,
            "evaluations_run": self.evaluations_run,
            "estopped": self.link.estop.is_set(),
            "estop_reaction_ms": self.safety.estop_reaction_ms,
            "estop_received_unix": self.link.estop_unix,
            "rate_overruns": self.rate.overruns,
            "rt_priority": self.settings.realtime.priority,
            "cpu": self.settings.realtime.cpu,
            "achieved_hz": self._tick_intervals / self._ticking_s if self._ticking_s > 0 else 0.0,
            "jitter_p50_ms": ticks.lateness_percentile_s(50) * 1000.0,
            "jitter_p99_ms": ticks.lateness_percentile_s(99) * 1000.0,
            "jitter_max_ms": ticks.max_lateness_s() * 1000.0,
            "intervention": getattr(self.intervention, "name", type(self.intervention).__name__)
            if self.intervention is not None
            else None,
            "intervened_steps": self.intervened_steps,
            "takeovers": self.takeovers,
        }
