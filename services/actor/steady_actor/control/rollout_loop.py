"""The on-policy worker's loop (PPO / A2C): synchronous rollouts of `rollout_steps`, as SB3 collects.

With weights version v frozen the worker collects exactly `rollout_steps` transitions (the run's
`n_steps`, from the hello reply), sends them as batches tagged v (a batch never mixes versions; the
last one is sent as soon as the rollout ends), then waits for a newer version at the barrier.
Episodes cross rollouts as in SB3: the env is reset only when an episode ends, never at a rollout
start. Exploration follows SB3 (`rollout_noise.py`). The recorded action is the unclipped sample
(what SB3's rollout buffer stores); the env gets `policy.env_action(sample)` (clipped, or unscaled
when `squash_output`). With observation statistics in the weights the policy sees normalized
observations and the transitions carry the raw ones.

Newer weights arriving during a rollout (the learner trained without this worker, which makes the
rollout stale) end it at once: the next step starts a rollout of the newer version, counted in
`abandoned_rollouts`; an older version is never acted with once a newer one is here.

The barrier keeps the control rate: the loop goes on ticking at `control_hz` while it waits.
`hold` (default): the env is not stepped; on entering the wait an env with a `hold(action)` method
gets `hold(safe_action)` once (a robot holds its last command otherwise), and the episode goes on
from its last observation. `discard`: the loop keeps stepping with v and its noise; those
transitions are not sent (`discarded_steps`). The wait of each rollout, from its last step to the
newer weights installed, is in `barrier_wait_p50_ms` / `_p99_ms` / `_max_ms`.

Commands as in the SAC loop (`safety.py`): estop holds the safe action at once and ends the loop;
stop ends it after the current step; pause holds the safe action (one env step) and waits, and that
paused episode ends there. So that the rollout stays a true sequence for the learner, the step
taken with the safe action is recorded (action = the safe action in policy space, truncated); a
step that produced non-finite output is recorded as a truncated stand-in that ends at the last
finite observation with reward 0 (and counted in `non_finite_episodes`). `max_steps` and
`max_episodes` are checked between rollouts (a worker leaves with whole rollouts).

An intervention source (`loop_base.py`) is asked at every rollout step after the noise drew its
sample; an intervened step records the policy-space action whose env action the source commanded,
flagged intervened (the learner leaves it out of the losses, docs/interventions.md).

An evaluation actor (role eval) runs the run's evaluation protocol as in the SAC loop
(`loop_base.py`), each episode with `predict(deterministic=True)`: `env_action(mean)`.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import numpy as np
from steady_shared.finite import all_finite
from steady_shared.policies.actor_critic import ActorCriticPolicy
from steady_shared.protocol.messages import ON_POLICY_ALGORITHMS, HelloReply

from steady_actor.control.loop_base import LoopBase
from steady_actor.control.rollout_noise import RolloutNoise
from steady_actor.control.timing import TickStats
from steady_actor.transport.batching import Transition

log = logging.getLogger(__name__)

UNPACED_POLL_S = 0.005
"""An unpaced worker (control_hz 0: a simulation) waiting at the barrier goes round its loop (stop,
estop, pause) this often; new weights wake it at once. At 1 ms the waits of 8 workers cost about a
tenth of their interpreters' time (py-spy, issue 17); a paced worker ticks at its control rate."""

SEND, DISCARD, EVALUATE = "send", "discard", "evaluate"
"""What a step is for: a rollout's transition, a step at the discard barrier, an evaluation step."""


class RolloutLoop(LoopBase):
    """Runs synchronous rollouts on one env until a limit is reached or a stop is requested."""

    noise: RolloutNoise

    def _configure(self, reply: HelloReply) -> None:
        settings = self.settings
        if reply.algorithm not in ON_POLICY_ALGORITHMS:
            raise ValueError(f"the rollout loop runs ppo or a2c, not {reply.algorithm!r}")
        if reply.rollout_steps < 1:
            raise ValueError(f"a {reply.algorithm} run needs rollout_steps >= 1, got {reply.rollout_steps}")
        for flag, given in (
            ("--eval-every-episodes", settings.eval_every_episodes > 0),
            ("--eval-between-episodes", settings.eval_between_episodes),
            ("--sync-at-reset", settings.sync_at_reset),
        ):
            if given:
                raise ValueError(
                    f"{flag} does not apply to a {reply.algorithm} worker (its rollouts are synchronous; "
                    "evaluate with an actor of role eval)"
                )
        self.algorithm = reply.algorithm
        self._exploration = reply.exploration
        self.barrier = settings.barrier
        self.rollout_steps = reply.rollout_steps
        self.noise = RolloutNoise(
            settings.noise_seed if settings.noise_seed is not None else settings.seed,
            settings.sde_sample_freq if settings.sde_sample_freq is not None else reply.sde_sample_freq,
        )
        self.waits = TickStats()
        """Barrier waits, one per completed rollout (the histogram gives their percentiles)."""
        self.policy: ActorCriticPolicy | None = None
        self.rollouts = 0
        self.abandoned_rollouts = 0
        self.discarded_steps = 0
        self._obs: np.ndarray | None = None
        """The observation the next step acts on; None: the next step starts an episode (reset)."""
        self._return = 0.0
        self._length = 0
        self._cut = False
        """The episode in progress ends otherwise than by the env (a pause, non-finite input)."""
        self._last_step_at = 0.0
        self._eval_point = 0

    # -- weights ---------------------------------------------------------------------------------
    def _take(self) -> bool:
        """Install the newest weights the link holds; False when there are none."""
        policy = self._take_weights()
        if policy is None:
            return False
        assert isinstance(policy, ActorCriticPolicy)  # the link builds the run's policy
        self.policy = policy
        self._exploration = "gsde" if policy.config.use_sde else "gaussian"
        return True

    def _install(self) -> None:
        self._take()

    def _can_evaluate(self) -> bool:
        return self.policy is not None

    # -- the loop --------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        self.settings.realtime.apply()
        if self.settings.role == "eval":
            self._evaluation_loop()
        else:
            self._training_loop()
        self._flush()
        self._final_evaluation()
        if self.link.estop.is_set():
            self.safety.emergency_stop()
        return self.summary()

    def _training_loop(self) -> None:
        while not self._stopping() and self.policy is None:
            if not self._take():
                self._tick_idle()
        while not self._should_stop():
            if self.link.paused.is_set():
                self._pause()
                continue
            if self._rollout() and not self._should_stop():
                self._barrier()

    def _should_stop(self) -> bool:
        settings = self.settings
        return self._stopping() or bool(
            (settings.max_steps and self.steps_total >= settings.max_steps)
            or (settings.max_episodes and self.episodes >= settings.max_episodes)
        )

    def _rollout(self) -> bool:
        """Collect one rollout with the installed weights; True when all `rollout_steps` were sent."""
        assert self.policy is not None and self.weights is not None
        policy, version = self.policy, self.weights.version
        if self.link.reseed_to is not None:
            self.noise.reseed(self.link.reseed_to)
            self.link.reseed_to = None
        self.noise.start_rollout(policy)
        n = 0
        while n < self.rollout_steps:
            if self._stopping():
                return False
            if self._take():  # newer weights: this rollout is stale, start one of them
                self.abandoned_rollouts += 1
                self._flush()
                return False
            if self.link.paused.is_set():
                n += self._pause(policy, version)
                continue
            n += self._next_step(policy, version, n, SEND)
        self._flush()
        self.rollouts += 1
        return True

    def _barrier(self) -> None:
        """Wait for newer weights without breaking the control rate (see the module docstring)."""
        assert self.policy is not None and self.weights is not None
        policy, version = self.policy, self.weights.version
        started, n = self._last_step_at, self.rollout_steps
        if self.barrier == "hold":
            self._hold_for_barrier()
        while not self._stopping():
            if self._take():
                self.waits.add(time.perf_counter(), time.perf_counter() - started)
                return
            if self.link.paused.is_set():
                self._pause()
                continue
            if self.barrier == "hold":
                self._tick_idle()
                continue
            n += self._next_step(policy, version, n, DISCARD)

    def _hold_for_barrier(self) -> None:
        hold = getattr(self.env.unwrapped, "hold", None)
        if callable(hold):
            try:
                hold(self.safety.action)
            except Exception:  # a robot that cannot hold now must not end the loop
                log.exception("the env's hold(safe_action) failed at the barrier")

    def _tick_idle(self) -> None:
        """One tick of the schedule without stepping, counted like a step's (the rate goes on while
        the env is held); a short sleep when the loop is unpaced."""
        if self.settings.control_hz <= 0:
            self.link.wait_for_weights(UNPACED_POLL_S)  # back at once when they come
            return
        self._tick()

    def _pause(self, policy: ActorCriticPolicy | None = None, version: int = -1) -> int:
        """Hold the safe action and wait out the pause; the paused episode ends. Returns the number
        of transitions recorded (1 when an episode was in progress during a rollout)."""
        recorded = 0
        if self._obs is not None:
            result = self.safety.hold()
            if policy is not None:
                self._record_safe_step(policy, version, result)  # which ends the episode
                recorded = 1
            else:
                self._cut = True
                self._end_episode(deterministic=False)
        self._wait_while_paused()
        return recorded

    # -- evaluation ------------------------------------------------------------------------------
    def _evaluation_episode(self, point: int) -> None:
        policy, weights = self.policy, self.weights
        assert policy is not None and weights is not None
        self._obs = None  # an evaluation episode starts from a reset
        self._eval_point = point
        while not self._halted():
            if self.link.paused.is_set():  # a paused evaluation episode is dropped and run again
                if self._obs is not None:
                    self.safety.hold()
                    self._obs = None
                self._wait_while_paused()
                continue
            if self._obs is None and not self._reset(deterministic=True):
                continue
            self._step(policy, weights.version, EVALUATE)
            if self._obs is None:  # the episode ended (and was reported)
                break
        if self._obs is not None:
            self._obs = None  # stopped: an episode cut short is not reported

    # -- steps -----------------------------------------------------------------------------------
    def _reset(self, *, deterministic: bool = False) -> bool:
        self._obs = self._reset_env(deterministic=deterministic)
        self._return, self._length = 0.0, 0
        self._cut = False
        return self._obs is not None

    def _next_step(self, policy: ActorCriticPolicy, version: int, n: int, purpose: str) -> int:
        """Step `n` of the noise schedule (after a reset when an episode must start); 1 when a step
        was taken, 0 when the reset failed."""
        if self._obs is None and not self._reset():
            return 0
        self.noise.before_step(n)
        self._step(policy, version, purpose)
        return 1

    def _step(self, policy: ActorCriticPolicy, version: int, purpose: str) -> None:
        obs = self._obs
        assert obs is not None
        if self.link.estop.is_set():
            self.safety.emergency_stop()
            return
        now = self._last_step_at = self._tick()
        x = self._policy_input(obs)
        sample = policy.mean_action(x) if purpose == EVALUATE else self.noise.sample(policy, x)
        if not all_finite(sample):
            self.safety.unsafe_input("the policy's action is not finite")
            self._stand_in(policy, version, obs, purpose)
            return
        env_action = policy.env_action(sample)
        intervened = False
        if purpose != EVALUATE and self.intervention is not None:
            override, safe = self._override(obs, self._length)
            if not safe:
                self._stand_in(policy, version, obs, purpose)
                return
            if override is not None:  # recorded as the policy-space action whose env action it is
                env_action, sample, intervened = override, self._policy_space(policy, override), True
        result = self._env_step(env_action, self._length, intervened=intervened)
        if result is None:
            self._stand_in(policy, version, obs, purpose, sample)
            return
        next_obs, reward, terminated, truncated = result
        step = Transition(obs, sample, reward, next_obs, terminated, truncated)
        self._advance(version, step, purpose, now, intervened=intervened)

    def _advance(
        self, version: int, step: Transition, purpose: str, now: float, *, intervened: bool = False
    ) -> None:
        """Count and record (or not) one transition, and end the episode when it is done."""
        self._return += step.reward
        self._length += 1
        if purpose == SEND:
            self._record(step, now, version, intervened=intervened)
            self.steps_total += 1
        elif purpose == DISCARD:
            self.discarded_steps += 1
        if step.terminated or step.truncated:
            self._end_episode(deterministic=purpose == EVALUATE)
        else:
            self._obs = step.next_obs

    def _policy_space(self, policy: ActorCriticPolicy, action: np.ndarray) -> np.ndarray:
        """The policy-space action whose `env_action` is `action` (env units, within the bounds)."""
        if not policy.config.squash_output:
            return action
        scaled: np.ndarray = 2.0 * (action - self.low) / (self.high - self.low) - 1.0
        return scaled.astype(np.float32)

    def _record_safe_step(self, policy: ActorCriticPolicy, version: int, result: Any) -> None:
        """Record the pause's safe-action step as the (truncated) end of its episode, counted in the
        episode's return, reward parts and continuity cost like any step the robot made."""
        obs = self._obs
        assert obs is not None
        self._cut = True  # the pause ends this episode, not the env
        next_obs = np.asarray(result[0], dtype=np.float32)
        reward = float(result[1])
        if all_finite(next_obs) and math.isfinite(reward):
            self._account_step(self.safety.action, reward, result[4] if len(result) > 4 else {})
        else:
            next_obs, reward = obs, 0.0
        action = self._policy_space(policy, self.safety.action)
        step = Transition(obs, action, reward, next_obs, bool(result[2]), True)
        self._advance(version, step, SEND, time.perf_counter())

    def _stand_in(
        self,
        policy: ActorCriticPolicy,
        version: int,
        obs: np.ndarray,
        purpose: str,
        sample: np.ndarray | None = None,
    ) -> None:
        """Record a non-finite step as a truncated transition ending at the last finite observation."""
        self._cut = True
        action = sample if sample is not None else self._policy_space(policy, self.safety.action)
        self._advance(version, Transition(obs, action, 0.0, obs, False, True), purpose, time.perf_counter())

    # -- episodes --------------------------------------------------------------------------------
    def _end_episode(self, *, deterministic: bool) -> None:
        self._obs = None
        if not deterministic:
            self.episodes += 1
            self._count_episode_ticks()
        if not self._length:
            return
        weights = self.weights
        assert weights is not None
        self._send_report(
            deterministic=deterministic,
            length=self._length,
            episode_return=self._return,
            policy_version=weights.version,
            weights_timesteps=weights.num_timesteps,
            eval_at_step=self._eval_point if deterministic else 0,
            cut=self._cut,
        )

    def summary(self) -> dict[str, Any]:
        waits = self.waits
        return {
            **super().summary(),
            "algorithm": self.algorithm,
            "exploration": self._exploration,
            "barrier": self.barrier,
            "rollout_steps": self.rollout_steps,
            "rollouts": self.rollouts,
            "abandoned_rollouts": self.abandoned_rollouts,
            "discarded_steps": self.discarded_steps,
            "barrier_waits": waits.count,
            "barrier_wait_p50_ms": waits.lateness_percentile_s(50) * 1000.0,
            "barrier_wait_p99_ms": waits.lateness_percentile_s(99) * 1000.0,
            "barrier_wait_max_ms": waits.max_lateness_s() * 1000.0,
        }
