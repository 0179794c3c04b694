"""The actor's fixed-rate control loop: observe, act with the local policy and its exploration, step,
record.

Per step the loop does only local work: the policy forward pass, the exploration strategy
(`exploration.py`, chosen by the run), env.step, copying the transition into a preallocated batch and,
when a batch is due, handing it to the link (which never blocks). New weights are swapped in by
reference at the configured point:
  - "immediate": at the next step;
  - "resample": at the next noise resample (the exploration noise and the policy change together);
  - "episode": at the next episode start.
Warm-up follows SB3: uniform random actions until the run has `learning_starts` steps (estimated from
the installed weights' step count plus this actor's steps since), unless the run asks for gSDE at
warm-up (`use_sde_at_warmup`).

Evaluation is deterministic, mu(s), for every strategy. An evaluation actor (role "eval") sends no
transitions: each time the newest weights pass a multiple of the run's `eval_every_steps` it runs
`eval_episodes` episodes with those weights, tagged with that step. A training actor can do the same
between its training episodes (`eval_between_episodes`).

Non-finite input (a NaN or infinite observation or reward from the env, or a non-finite action) holds
the safe action and ends the episode there; the bad transition is not recorded and the episode is
counted in `non_finite_episodes`. The loop itself goes on.

Weights that carry observation statistics (a run with `normalize`) come with a frozen normalizer:
the policy acts on normalized observations, the transitions carry the raw ones.

An intervention source (`steady_actor.intervention`, `loop_base.py`) is asked at every training step
after the policy chose: the policy and its noise stream advance either way, so an intervened step
leaves the exploration of the steps after it as it would have been.

Commands: stop ends after the current step; pause holds the safe action and waits (the paused
episode ends there, and a new one starts on resume); estop holds the safe action at once and stops
stepping for good (`safety.py`).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import gymnasium as gym
import numpy as np
from steady_shared.finite import all_finite
from steady_shared.policies.sac_actor import SACActorPolicy
from steady_shared.protocol.messages import HelloReply

from steady_actor.control.explorers import make_explorer
from steady_actor.control.loop_base import SWAP_POINTS, VERSIONS_KEPT, LoopBase, LoopSettings
from steady_actor.transport.batching import Transition

__all__ = ["SWAP_POINTS", "VERSIONS_KEPT", "ControlLoop", "LoopSettings", "env_step_s"]

log = logging.getLogger(__name__)


class ControlLoop(LoopBase):
    """Runs episodes on one env until a limit is reached or a stop is requested."""

    def _configure(self, reply: HelloReply) -> None:
        settings, env = self.settings, self.env
        self.learning_starts = reply.learning_starts
        self.use_sde_at_warmup = reply.use_sde_at_warmup
        self.explorer = make_explorer(
            reply.exploration,
            reply.exploration_params,
            seed=settings.noise_seed if settings.noise_seed is not None else settings.seed,
            low=self.low,
            high=self.high,
            control_hz=settings.control_hz,
            env_dt=env_step_s(env),
            sample_freq=settings.sde_sample_freq,
            run_sample_freq=reply.sde_sample_freq,
        )
        """One seeded noise stream for the whole run (until a reseed command)."""
        self.noise = self.explorer
        self.random = np.random.default_rng([settings.seed, 1])
        self.policy: SACActorPolicy | None = None
        self.sync_timeouts = 0
        self._steps_at_install = 0
        self.grants_credit = reply.grants_credit
        self.max_lead_steps = reply.max_lead_steps
        self.lead_wait_s = 0.0
        """Time this process waited for training credit (free-running lead bound, sync_at_reset)."""
        self.lead_waits = 0
        self.max_lead_seen = 0
        self._episode_lead = 0

    # -- weights ---------------------------------------------------------------------------------
    def _swap(self) -> None:
        policy = self._take_weights()
        if policy is None:
            return
        assert isinstance(policy, SACActorPolicy)  # the link builds the run's policy: SAC runs this loop
        self.policy = policy
        self._steps_at_install = self.steps_total
        self.explorer.on_policy(self.policy)

    @property
    def warming_up(self) -> bool:
        """SB3's rule, random actions while the run has fewer than learning_starts steps, with the
        run's count estimated as the installed weights' count plus this actor's steps since: never an
        over-estimate, so warm-up never ends early (exact with one actor, a little long with several)."""
        if self.policy is None or self.weights is None:
            return True
        if self.use_sde_at_warmup:
            return False
        run_steps = self.weights.num_timesteps + self.steps_total - self._steps_at_install
        return run_steps < self.learning_starts

    @property
    def policy_version(self) -> int:
        return -1 if self.warming_up or self.weights is None else self.weights.version

    @property
    def run_steps(self) -> int:
        """This actor's estimate of the run's step count (see `warming_up`)."""
        if self.weights is None:
            return 0
        return self.weights.num_timesteps + self.steps_total - self._steps_at_install

    # -- episodes --------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        settings = self.settings
        settings.realtime.apply()  # this thread only: the sender and receiver threads already run
        self._swap()
        if settings.role == "eval":
            self._evaluation_loop()
        else:
            self._training_loop()
        self._final_evaluation()
        if self.link.estop.is_set():
            self.safety.emergency_stop()
        return self.summary()

    def _training_loop(self) -> None:
        settings = self.settings
        while not self._should_stop():
            self._wait_while_paused()
            if self._should_stop():
                break
            self._episode(deterministic=False)
            if settings.eval_every_episodes and self.episodes % settings.eval_every_episodes == 0:
                for _ in range(settings.eval_episodes):
                    if self._should_stop(ignore_limits=True) or self.policy is None:
                        break
                    self._episode(deterministic=True)
            if (
                settings.eval_between_episodes
                and self.eval_every_steps
                and self.run_steps >= self._next_eval_point
            ):
                self._evaluate_point(self.run_steps)

    def _install(self) -> None:
        self._swap()

    def _can_evaluate(self) -> bool:
        return self.policy is not None

    def _evaluation_episode(self, point: int) -> None:
        self._episode(deterministic=True, eval_at_step=point, swap=False)

    def _should_stop(self, *, ignore_limits: bool = False) -> bool:
        if self._stopping():
            return True
        if ignore_limits:
            return False
        settings = self.settings
        return bool(
            (settings.max_steps and self.steps_total >= settings.max_steps)
            or (settings.max_episodes and self.episodes >= settings.max_episodes)
        )

    def _episode(self, *, deterministic: bool, eval_at_step: int = 0, swap: bool = True) -> None:
        if swap:
            self._swap()  # an episode start is a swap point in every mode
        if not deterministic:
            if self.link.reseed_to is not None:
                self.explorer.reseed(self.link.reseed_to)
                self.link.reseed_to = None
            self.explorer.start_episode()
        reset = self._reset_env(deterministic=deterministic)
        if reset is None:
            return  # an env that keeps failing is retried, not spun on
        obs = reset
        episode_return, length = 0.0, 0
        done = ended = False
        self._episode_lead = 0
        while not done:
            if not deterministic:
                self._hold_lead()
            if self.link.estop.is_set():
                self.safety.emergency_stop()
                break
            if self.link.paused.is_set():
                self.safety.hold()
                break
            if self._halted() if deterministic else self._stopping():
                break
            now = self._tick()
            action = self._choose(obs, length, deterministic)
            intervened = False
            if not deterministic and self.intervention is not None:  # no call per step without one
                override, safe = self._override(obs, length)
                if not safe:
                    break
                if override is not None:
                    action, intervened = override, True
            if not all_finite(action):
                self.safety.unsafe_input("the policy's action is not finite")
                break
            result = self._env_step(action, length, intervened=intervened)
            if result is None:
                break  # that transition is not recorded: the episode ends with the steps before it
            next_obs, reward, terminated, truncated = result
            episode_return += reward
            length += 1
            done = ended = bool(terminated or truncated)
            if not deterministic:
                version = self.policy_version
                step = Transition(obs, action, reward, next_obs, terminated, truncated)
                self._record(step, now, version, intervened=intervened)
                self.steps_total += 1
                if self.settings.max_steps and self.steps_total >= self.settings.max_steps:
                    done = True
            obs = next_obs
            if (self._halted() if deterministic else self._stopping()) and not self.link.estop.is_set():
                break  # an estop goes round once more: the top of the loop holds the safe action
        if not deterministic:
            self.episodes += 1
            self._count_episode_ticks()
            self._flush()
        self.max_lead_seen = max(self.max_lead_seen, self._episode_lead)  # per episode, not per step
        if length == 0:
            return  # paused or stopped before the first step: nothing to report
        self._report(deterministic, length, episode_return, eval_at_step, cut=not ended)
        if not deterministic and self.settings.sync_at_reset:
            self._await_fresh_weights()

    def _choose(self, obs: np.ndarray, step: int, deterministic: bool) -> np.ndarray:
        if deterministic and self.policy is not None:
            return self.policy.act(self._policy_input(obs), None)  # evaluation keeps its weights
        if self.settings.swap_at == "immediate" or self.warming_up:
            self._swap()  # while warming up there is no smooth noise to disturb: take weights at once
        if self.warming_up or self.policy is None:
            return self.random.uniform(self.low, self.high).astype(np.float32)
        if self.settings.swap_at == "resample" and step > 0 and self.explorer.resample_due(step):
            self._swap()
        return self.explorer.action(self.policy, self._policy_input(obs), step)

    def _policy_input(self, obs: np.ndarray) -> np.ndarray:
        """What the policy sees: `obs` through the installed weights' normalizer, if any."""
        return obs if self.normalizer is None else self.normalizer(obs)

    def _report(
        self, deterministic: bool, length: int, episode_return: float, eval_at_step: int, *, cut: bool
    ) -> None:
        self._send_report(
            deterministic=deterministic,
            length=length,
            episode_return=episode_return,
            policy_version=self.policy_version,
            weights_timesteps=self._acting_timesteps(deterministic),
            eval_at_step=eval_at_step,
            cut=cut,
            lead_wait_s=self.lead_wait_s,
            lead_steps=0 if deterministic else self._episode_lead,
        )

    # -- training credit (the learner's rate limiter, steady_learner.credit) -----------------------
    @property
    def lead(self) -> int:
        """This actor's steps the learner has not yet trained on and published weights for."""
        return self.steps_total - self.link.settled_transitions()

    def _hold_lead(self) -> None:
        """Before a training step: note the lead, and when free-running (control_hz 0) wait while it
        is at the run's bound. A real-time actor never waits here (only at a reset, sync_at_reset)."""
        if not self.grants_credit:
            return
        lead = self.lead
        self._episode_lead = max(self._episode_lead, lead)
        bound = self.max_lead_steps
        if bound and self.settings.control_hz == 0 and lead >= bound:
            self._wait_for_credit(bound - 1, timeout_s=None)

    def _wait_for_credit(self, at_most: int, *, timeout_s: float | None) -> bool:
        """Send the partial batch and wait until the lead is at most `at_most` (False: the timeout
        passed first). A stop, pause or estop ends the wait at once."""
        self._flush()  # the learner can only train on what it has
        ledger = self.link.credit
        started = last_said = time.monotonic()
        reached = True
        while True:
            ledger.granted_event.clear()
            if self.lead <= at_most or self._should_stop(ignore_limits=True) or self.link.paused.is_set():
                break
            now = time.monotonic()
            if timeout_s is not None and now - started >= timeout_s:
                reached = False
                break
            if now - last_said >= 10.0:
                log.info(
                    "waiting for the learner to train: %d of this actor's steps not yet trained on "
                    "(goes on at %d), %.0f s so far",
                    self.lead,
                    at_most,
                    now - started,
                )
                last_said = now
            ledger.granted_event.wait(0.01)
            if self.warming_up:
                self._swap()
        self.lead_wait_s += time.monotonic() - started
        self.lead_waits += 1
        return reached

    def _acting_timesteps(self, deterministic: bool) -> int:
        """Learner steps of the weights that chose this episode's actions (0: warm-up random)."""
        if self.weights is None or (not deterministic and self.warming_up):
            return 0
        return self.weights.num_timesteps

    def _await_fresh_weights(self) -> None:
        """sync_at_reset: wait until the learner has trained on all of this actor's steps and
        published those weights (bounded by sync_timeout_s; counted in sync_timeouts when it runs
        out). A learner that grants no credit (older than protocol 5): wait for weights whose step
        count reaches this actor's own."""
        if self.grants_credit:
            if not self._wait_for_credit(0, timeout_s=self.settings.sync_timeout_s):
                self.sync_timeouts += 1
                log.warning(
                    "the learner had not trained on step %d within %.0f s",
                    self.steps_total,
                    self.settings.sync_timeout_s,
                )
            self._swap()
            return
        deadline = time.monotonic() + self.settings.sync_timeout_s
        while time.monotonic() < deadline and not self._should_stop(ignore_limits=True):
            self._swap()
            if self.weights is not None and self.weights.num_timesteps >= self.steps_total:
                return
            time.sleep(0.002)
        if not self._should_stop(ignore_limits=True):
            self.sync_timeouts += 1
            log.warning(
                "no weights trained on step %d within %.0f s", self.steps_total, self.settings.sync_timeout_s
            )

    def summary(self) -> dict[str, Any]:
        return {
            **super().summary(),
            "exploration": self.explorer.name,
            "sync_timeouts": self.sync_timeouts,
            "grants_credit": self.grants_credit,
            "max_lead_steps": self.max_lead_steps,
            "max_lead_seen": self.max_lead_seen,
            "lead_wait_s": self.lead_wait_s,
            "lead_waits": self.lead_waits,
        }


def env_step_s(env: gym.Env[Any, Any]) -> float | None:
    """The env's own step duration: `dt` if it has one, else 1 / metadata's render_fps, else None."""
    dt = getattr(env.unwrapped, "dt", None)
    if isinstance(dt, int | float) and dt > 0:
        return float(dt)
    fps = env.metadata.get("render_fps")
    return 1.0 / float(fps) if isinstance(fps, int | float) and fps > 0 else None
