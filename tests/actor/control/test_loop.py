"""The control loop with a real (unconnected) Zenoh session: weights take effect at the configured
swap point, the exploration matrix changes exactly at the schedule's steps, evaluation is mu(s)."""

import threading
import time
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import zenoh
from steady_actor.control.explorers import GSDEExplorer
from steady_actor.control.sac_loop import ControlLoop, LoopSettings
from steady_actor.intervention.source import InterventionSource
from steady_actor.transport.link import ActorLink
from steady_actor.video import EvaluationVideos
from steady_shared.policies.obs_normalization import ObsNormalizer, to_weights
from steady_shared.policies.sac_actor import PolicyConfig
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.messages import ActorHello, BoxSpace, EpisodeReport, HelloReply, PolicyWeights

EPISODE = 12


def _weights(version: int, num_timesteps: int = 0) -> bytes:
    rng = np.random.default_rng(version)
    arrays = {
        "latent.0.weight": rng.normal(size=(8, 3)).astype(np.float32),
        "latent.0.bias": rng.normal(size=8).astype(np.float32),
        "mu.weight": rng.normal(size=(1, 8)).astype(np.float32),
        "mu.bias": np.zeros(1, np.float32),
        "log_std": np.full((8, 1), -1.0, np.float32),
    }
    config = PolicyConfig(activation="relu", clip_mean=2.0, use_expln=False, full_std=True, net_arch=[8])
    return encode(
        PolicyWeights(
            run_id="run",
            version=version,
            num_timesteps=num_timesteps,
            n_updates=0,
            arrays=arrays,
            config=config.to_dict(),
        )
    )


class Recorder(gym.Wrapper[Any, Any, Any, Any]):
    """Records, per step, the weights version and the exploration matrix the loop used; can inject
    new weights at a given global step, as the receiver thread would."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        self.loop: ControlLoop | None = None
        self.inject: dict[int, bytes] = {}
        self.steps: list[tuple[int, int, np.ndarray | None]] = []
        self.actions: list[np.ndarray] = []

    def step(self, action: Any) -> Any:
        loop = self.loop
        assert loop is not None and loop.weights is not None
        explorer = loop.explorer
        theta = explorer.exploration_matrix if isinstance(explorer, GSDEExplorer) else None
        self.steps.append((len(self.steps), loop.weights.version, theta))
        self.actions.append(np.array(action))
        if len(self.steps) in self.inject:
            loop.link._store_weights(self.inject[len(self.steps)])
        return self.env.step(action)


def _loop(
    session: zenoh.Session,
    settings: LoopSettings,
    sde_sample_freq: int = 4,
    learning_starts: int = 0,
    eval_every_steps: int = 0,
    intervention: InterventionSource | None = None,
    takes_interventions: bool = True,
    video: EvaluationVideos | None = None,
) -> tuple[ControlLoop, Recorder]:
    env = Recorder(gym.wrappers.TimeLimit(gym.make("Pendulum-v1").unwrapped, EPISODE))
    space = env.observation_space
    assert isinstance(space, gym.spaces.Box)
    box = BoxSpace.of(space.low, space.high)
    hello = ActorHello(
        run_id="run",
        actor_id="a0",
        observation_space=box,
        action_space=BoxSpace.of([-2.0], [2.0]),
        control_hz=0.0,
        exploration="gsde",
        sde_sample_freq=0,
        seed=0,
    )
    link = ActorLink(
        session,
        hello,
        queue_capacity=64,
        action_low=np.array([-2.0], np.float32),
        action_high=np.array([2.0], np.float32),
    )
    reply = HelloReply(
        run_id="run",
        actor_id="a0",
        accepted=True,
        reason="",
        weights_version=0,
        learning_starts=learning_starts,
        use_sde_at_warmup=False,
        sde_sample_freq=sde_sample_freq,
        eval_every_steps=eval_every_steps,
        eval_episodes=2,
        takes_interventions=takes_interventions,
    )
    link._store_weights(_weights(0))
    loop = ControlLoop(
        env, link, reply, settings, stop=threading.Event(), intervention=intervention, video=video
    )
    env.loop = loop
    return loop, env


@pytest.mark.parametrize(
    ("swap_at", "first_step_with_v1"), [("immediate", 6), ("resample", 8), ("episode", 12)]
)
def test_new_weights_take_effect_at_the_configured_point(
    session: zenoh.Session, swap_at: str, first_step_with_v1: int
) -> None:
    loop, env = _loop(session, LoopSettings(swap_at=swap_at, max_episodes=2))
    env.inject[6] = _weights(1)  # arrives during step 5 (0-based), resample every 4 steps
    loop.run()
    versions = [version for _, version, _ in env.steps]
    assert versions.index(1) == first_step_with_v1
    assert loop.summary()["weights_versions_installed"] == [0, 1]
    loop.link.close(flush_timeout_s=0)


@pytest.mark.parametrize("n", [1, 3, 5, -1])
def test_matrix_changes_exactly_on_schedule(session: zenoh.Session, n: int) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=2), sde_sample_freq=n)
    loop.run()
    for step, _, theta in env.steps[1:]:
        previous = env.steps[step - 1][2]
        in_episode = step % EPISODE
        expect_new = in_episode == 0 or (n > 0 and in_episode % n == 0)
        assert (theta is not previous) == expect_new, (n, step)
    loop.link.close(flush_timeout_s=0)


def test_warm_up_is_uniform_then_gsde(session: zenoh.Session) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=1), learning_starts=100)
    env.inject[4] = _weights(
        1, num_timesteps=150
    )  # arrives during step 3: the learner passed learning_starts
    loop.run()
    assert all(theta is None for _, _, theta in env.steps[:4])  # uniform random actions
    assert all(theta is not None for _, _, theta in env.steps[4:])  # gSDE from the very next step
    assert env.steps[4][1] == 1
    loop.link.close(flush_timeout_s=0)


def test_evaluation_episodes_act_with_mu_only(session: zenoh.Session) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=1, eval_every_episodes=1, eval_episodes=1))
    loop.run()
    assert len(env.actions) == 2 * EPISODE
    assert loop.steps_total == EPISODE  # evaluation steps are not training data
    loop.link.close(flush_timeout_s=0)


def test_summary_reports_the_whole_run_rate(session: zenoh.Session) -> None:
    loop, _ = _loop(session, LoopSettings(max_episodes=2, control_hz=500.0))
    summary = loop.run()
    assert 0 < summary["achieved_hz"] <= 500 * 1.001  # paced: never faster than the rate, even after overruns
    assert summary["steps_total"] == 2 * EPISODE
    assert 0 <= summary["jitter_p50_ms"] <= summary["jitter_p99_ms"] <= summary["jitter_max_ms"]
    loop.link.close(flush_timeout_s=0)


def test_warm_up_counts_its_own_steps_since_the_weights_like_sb3(session: zenoh.Session) -> None:
    # weights v0 have seen 0 steps; with learning_starts=5 a lone actor (SB3's case) explores with
    # gSDE from its 6th step on, without waiting for the learner to publish again
    loop, env = _loop(session, LoopSettings(max_episodes=1), learning_starts=5)
    loop.run()
    assert all(theta is None for _, _, theta in env.steps[:5])
    assert all(theta is not None for _, _, theta in env.steps[5:])
    loop.link.close(flush_timeout_s=0)


def test_a_chosen_training_actor_evaluates_every_n_run_steps(session: zenoh.Session) -> None:
    settings = LoopSettings(max_episodes=5, eval_between_episodes=True)
    loop, env = _loop(session, settings, eval_every_steps=2 * EPISODE)
    sent: list[Any] = []
    loop.link.send = sent.append  # type: ignore[method-assign]
    loop.run()
    reports = [m for m in sent if isinstance(m, EpisodeReport)]
    evals = [r for r in reports if r.deterministic]
    # run steps 24 and 48 are passed after training episodes 2 and 4: two points of 2 episodes each
    assert [r.eval_at_step for r in evals] == [24, 24, 48, 48]
    assert loop.evaluations_run == 2 and loop.steps_total == 5 * EPISODE
    assert all(r.eval_at_step == 0 and r.noise_resamples > 0 for r in reports if not r.deterministic)
    assert len(env.actions) == 5 * EPISODE + 4 * EPISODE
    loop.link.close(flush_timeout_s=0)


def test_estop_holds_the_safe_action_and_stops_stepping(session: zenoh.Session) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=3))
    original_step = env.step

    def step_then_estop(action: Any) -> Any:
        if len(env.actions) == 7:
            loop.link.estop_at = time.perf_counter()
            loop.link.estop.set()
            loop.link.stop_requested.set()
        return original_step(action)

    env.step = step_then_estop  # type: ignore[method-assign]
    summary = loop.run()
    assert len(env.actions) == 9  # 8 steps, then the safe action once, then nothing
    np.testing.assert_array_equal(env.actions[-1], [0.0])
    assert summary["estopped"] and summary["estop_reaction_ms"] is not None
    assert summary["estop_reaction_ms"] < 100
    loop.link.close(flush_timeout_s=0)


def test_pause_holds_the_safe_action_and_waits_for_resume(session: zenoh.Session) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=2))
    original_step = env.step
    resumed: list[int] = []

    def step_then_pause(action: Any) -> Any:
        if len(env.actions) == 3:
            loop.link.paused.set()
            threading.Timer(0.2, lambda: (resumed.append(len(env.actions)), loop.link.paused.clear())).start()
        return original_step(action)

    env.step = step_then_pause  # type: ignore[method-assign]
    loop.run()
    # 4 steps, the safe action, nothing while paused, then a full episode (the paused one counts)
    assert resumed == [5]
    np.testing.assert_array_equal(env.actions[4], [0.0])
    assert len(env.actions) == 5 + EPISODE and loop.episodes == 2
    loop.link.close(flush_timeout_s=0)


class NaNAt(gym.Wrapper[Any, Any, Any, Any]):
    """Returns a NaN observation at the given global step (0-based), or from reset when `at_reset`."""

    def __init__(self, env: Recorder, step: int, *, at_reset: bool = False) -> None:
        super().__init__(env)
        self.at, self.at_reset, self.count, self.resets = step, at_reset, 0, 0

    def reset(self, **kwargs: Any) -> Any:
        obs, info = self.env.reset(**kwargs)
        self.resets += 1
        if self.at_reset and self.resets == 1:
            obs = np.full_like(obs, np.nan)
        return obs, info

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.count += 1
        if self.count - 1 == self.at:
            obs = np.full_like(obs, np.nan)
        return obs, reward, terminated, truncated, info


def test_a_nan_observation_holds_the_safe_action_and_ends_only_that_episode(session: zenoh.Session) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=2))
    loop.env = NaNAt(env, 4)
    sent: list[Any] = []
    loop.link.send = sent.append  # type: ignore[method-assign]
    summary = loop.run()
    # steps 0..4 (the 5th returned NaN), then the safe action once, then a whole second episode
    assert len(env.actions) == 5 + 1 + EPISODE
    np.testing.assert_array_equal(env.actions[5], [0.0])
    assert summary["non_finite_episodes"] == 1 and summary["episodes"] == 2
    batches = [m for m in sent if not isinstance(m, EpisodeReport)]
    assert sum(b.size for b in batches) == 4 + EPISODE  # the NaN transition was never recorded
    assert all(np.isfinite(b.observations).all() and np.isfinite(b.next_observations).all() for b in batches)
    reports = [m for m in sent if isinstance(m, EpisodeReport)]
    assert [r.length for r in reports] == [4, EPISODE]
    loop.link.close(flush_timeout_s=0)


def test_a_nan_reset_observation_holds_the_safe_action_and_tries_again(session: zenoh.Session) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=1))
    loop.env = NaNAt(env, -1, at_reset=True)
    summary = loop.run()
    np.testing.assert_array_equal(env.actions[0], [0.0])  # held before anything else
    assert len(env.actions) == 1 + EPISODE and summary["non_finite_episodes"] == 1
    loop.link.close(flush_timeout_s=0)


def test_weights_with_obs_statistics_make_the_policy_see_normalized_obs(session: zenoh.Session) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=1))
    plain = decode(_weights(1), expect=PolicyWeights)
    normalizer = ObsNormalizer(
        np.array([0.5, -0.5, 1.0], np.float32), np.full(3, 0.25, np.float32), 5.0, 1e-8
    )
    arrays, config = to_weights(plain.arrays, plain.config, normalizer)
    loop.link._store_weights(encode(replace(plain, arrays=arrays, config=config)))
    sent: list[Any] = []
    loop.link.send = sent.append  # type: ignore[method-assign]
    loop.run()
    assert loop.normalizer == normalizer and loop.policy is not None
    batches = [m for m in sent if not isinstance(m, EpisodeReport)]
    obs = np.concatenate([b.observations for b in batches])
    actions = np.concatenate([b.actions for b in batches])
    assert np.abs(obs).max() <= 8.0 + 1e-6  # raw Pendulum observations: cos, sin, speed
    for (_, _, theta), o, a in zip(env.steps, obs, actions, strict=True):
        np.testing.assert_allclose(a, loop.policy.act(normalizer(o), theta), atol=1e-6)
    loop.link.close(flush_timeout_s=0)
