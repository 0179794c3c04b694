"""The on-policy worker loop with a real (unconnected) Zenoh session and a learner stand-in that
publishes version v+1 once it has the worker's whole rollout of v: exact rollouts, unclipped
actions, SB3's resampling rule and actions, episodes across rollouts, both barriers, commands."""

from __future__ import annotations

import threading
import time
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import zenoh
from steady_actor.control.rollout_loop import RolloutLoop
from steady_actor.control.sac_loop import LoopSettings
from steady_actor.transport.link import ActorLink
from steady_shared.policies.actor_critic import ActorCriticConfig
from steady_shared.policies.obs_normalization import ObsNormalizer, to_weights
from steady_shared.protocol.codec import encode
from steady_shared.protocol.messages import ActorHello, BoxSpace, EpisodeReport, HelloReply, PolicyWeights

from tests.float32 import assert_f32_close

EPISODE = 7
"""Episode length of the test env: not a divisor of the rollout lengths, so episodes cross rollouts."""


class StepEnv(gym.Env[np.ndarray, np.ndarray]):
    """A deterministic 3-observation, 1-action env that records what it is given."""

    def __init__(self, episode: int = EPISODE) -> None:
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (3,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.episode = episode
        self.actions: list[np.ndarray] = []
        self.resets = 0
        self.t = 0
        self.state = np.zeros(3, np.float32)
        self.on_step: Any = None

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict[str, Any]]:
        self.resets += 1
        self.t = 0
        self.state = np.array([0.5, -0.25, float(self.resets)], np.float32)
        return self.state.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.actions.append(np.array(action, np.float32))
        if self.on_step is not None:
            self.on_step(len(self.actions))
        self.t += 1
        self.state = (0.9 * self.state + np.array([float(action[0]), 0.1, 0.0], np.float32)).astype(
            np.float32
        )
        return self.state.copy(), -(float(action[0]) ** 2), False, self.t >= self.episode, {}


class HoldingEnv(StepEnv):
    """A robot env with `hold(action)` (the barrier calls it once per wait)."""

    def __init__(self) -> None:
        super().__init__()
        self.holds: list[np.ndarray] = []

    def hold(self, action: np.ndarray) -> None:
        self.holds.append(np.array(action))


def run_reply(rollout_steps: int, sde_sample_freq: int, **fields: Any) -> HelloReply:
    """The learner's accepted reply for a PPO run."""
    given: dict[str, Any] = {"algorithm": "ppo", "eval_every_steps": 0, "eval_episodes": 1, **fields}
    return HelloReply(
        run_id="run",
        actor_id="w0",
        accepted=True,
        reason="",
        weights_version=0,
        learning_starts=0,
        use_sde_at_warmup=False,
        sde_sample_freq=sde_sample_freq,
        rollout_steps=rollout_steps,
        **given,
    )


def ac_weights(version: int, *, use_sde: bool = True, bias: float = 1.5, **extra: Any) -> PolicyWeights:
    """Tiny actor-critic weights; `bias` pushes the mean past the action bounds (so clipping shows)."""
    rng = np.random.default_rng(version + 10)
    config = ActorCriticConfig(activation="tanh", pi_arch=[8], vf_arch=[4], use_sde=use_sde)
    arrays = {
        "pi.0.weight": rng.normal(size=(8, 3)).astype(np.float32),
        "pi.0.bias": rng.normal(size=8).astype(np.float32),
        "vf.0.weight": rng.normal(size=(4, 3)).astype(np.float32),
        "vf.0.bias": np.zeros(4, np.float32),
        "mu.weight": rng.normal(size=(1, 8)).astype(np.float32),
        "mu.bias": np.full(1, bias, np.float32),
        "value.weight": rng.normal(size=(1, 4)).astype(np.float32),
        "value.bias": np.zeros(1, np.float32),
        "log_std": np.full((8, 1) if use_sde else (1,), -0.5, np.float32),
    }
    return PolicyWeights(
        run_id="run",
        version=version,
        num_timesteps=extra.pop("num_timesteps", 0),
        n_updates=0,
        arrays=extra.pop("arrays", arrays),
        config=extra.pop("config", config.to_dict()),
    )


class Rig:
    """The loop, its env, what it sent, and a learner stand-in publishing v+1 after each rollout of v."""

    def __init__(
        self,
        session: zenoh.Session,
        env: StepEnv,
        *,
        rollout_steps: int = 5,
        sde_sample_freq: int = -1,
        barrier: str = "hold",
        publish_delay_s: float = 0.0,
        make_weights: Any = ac_weights,
        intervention: Any = None,
        **settings: Any,
    ) -> None:
        obs_space, act_space = env.observation_space, env.action_space
        assert isinstance(obs_space, gym.spaces.Box) and isinstance(act_space, gym.spaces.Box)
        hello = ActorHello(
            run_id="run",
            actor_id="w0",
            observation_space=BoxSpace.of(obs_space.low, obs_space.high),
            action_space=BoxSpace.of(act_space.low, act_space.high),
            control_hz=0.0,
            exploration="gsde",
            sde_sample_freq=0,
            seed=0,
        )
        self.link = ActorLink(
            session,
            hello,
            queue_capacity=64,
            action_low=act_space.low.astype(np.float32),
            action_high=act_space.high.astype(np.float32),
        )
        self.link.algorithm = "ppo"
        self.reply = run_reply(rollout_steps, sde_sample_freq, takes_interventions=True)
        self.sent: list[Any] = []
        self.make_weights = make_weights
        self.delay = publish_delay_s
        self.link.send = self._receive  # type: ignore[method-assign]
        self._publish(0)
        self.env = env
        self.loop = RolloutLoop(
            env,
            self.link,
            self.reply,
            LoopSettings(batch_size=3, barrier=barrier, **settings),
            threading.Event(),
            intervention,
        )
        self.timers: list[threading.Timer] = []

    def _publish(self, version: int) -> None:
        self.link._store_weights(encode(self.make_weights(version)))

    def _receive(self, item: Any) -> None:
        self.sent.append(item)
        if isinstance(item, EpisodeReport):
            return
        version = item.policy_version
        if sum(b.size for b in self.batches() if b.policy_version == version) == self.loop.rollout_steps:
            timer = threading.Timer(self.delay, self._publish, (version + 1,))
            self.timers.append(timer)
            timer.start()

    def batches(self) -> list[Any]:
        return [b for b in self.sent if not isinstance(b, EpisodeReport)]

    def run(self) -> dict[str, Any]:
        try:
            return self.loop.run()
        finally:
            for timer in self.timers:
                timer.cancel()
            self.link.close(flush_timeout_s=0)


def _versions(rig: Rig) -> list[int]:
    return [b.policy_version for b in rig.batches() for _ in range(b.size)]


def test_every_version_gets_exactly_one_rollout_of_n_steps_in_batches_of_its_own(
    session: zenoh.Session,
) -> None:
    rig = Rig(session, StepEnv(), rollout_steps=5, max_steps=20)
    summary = rig.run()
    assert _versions(rig) == [v for v in range(4) for _ in range(5)]
    # the last batch of each rollout is cut at once: 5 = 3 + 2 per rollout
    assert [b.size for b in rig.batches()] == [3, 2] * 4
    assert summary["rollouts"] == 4 and summary["barrier_waits"] == 3
    assert summary["weights_versions_installed"] == [0, 1, 2, 3]  # no wait after the last one


def test_actions_are_the_unclipped_samples_and_the_env_got_them_clipped(session: zenoh.Session) -> None:
    env = StepEnv()
    rig = Rig(session, env, rollout_steps=6, max_steps=12, make_weights=lambda v: ac_weights(v, bias=3.0))
    rig.run()
    recorded = np.concatenate([b.actions for b in rig.batches()])
    given = np.stack(env.actions)
    assert (np.abs(recorded) > 1.0).any(), "the test must make the sample leave the bounds"
    np.testing.assert_array_equal(given, np.clip(recorded, -1.0, 1.0))


@pytest.mark.parametrize("freq", [-1, 1, 2, 3, 5, 8])
def test_the_matrix_is_drawn_as_often_as_sb3_draws_it(session: zenoh.Session, freq: int) -> None:
    # collect_rollouts: reset_noise at the start, and before step n when freq > 0 and n % freq == 0
    n_steps, rollouts = 5, 3
    rig = Rig(session, StepEnv(), rollout_steps=n_steps, sde_sample_freq=freq, max_steps=n_steps * rollouts)
    summary = rig.run()
    per_rollout = 1 + (sum(1 for n in range(n_steps) if n % freq == 0) if freq > 0 else 0)
    assert summary["noise_resamples"] == per_rollout * rollouts


def test_gaussian_runs_draw_one_eps_per_step(session: zenoh.Session) -> None:
    rig = Rig(
        session, StepEnv(), rollout_steps=4, max_steps=8, make_weights=lambda v: ac_weights(v, use_sde=False)
    )
    summary = rig.run()
    assert summary["noise_resamples"] == 8 and summary["steps_total"] == 8


def test_episodes_cross_rollouts_and_reset_only_at_their_end(session: zenoh.Session) -> None:
    env = StepEnv(episode=EPISODE)
    rig = Rig(session, env, rollout_steps=5, max_steps=20)
    rig.run()
    assert env.resets == 1 + 20 // EPISODE  # steps 7 and 14 end episodes; no reset at steps 5, 10, 15
    batches = rig.batches()
    obs = np.concatenate([b.observations for b in batches])
    nxt = np.concatenate([b.next_observations for b in batches])
    done = np.concatenate([b.truncated for b in batches])
    for t in range(1, 20):  # a rollout starts where the previous one left off
        if not done[t - 1]:
            np.testing.assert_array_equal(obs[t], nxt[t - 1])
    assert list(np.flatnonzero(done)) == [6, 13]
    reports = [r for r in rig.sent if isinstance(r, EpisodeReport)]
    assert [r.length for r in reports] == [EPISODE, EPISODE]


def test_hold_barrier_steps_nothing_and_holds_the_safe_action_once(session: zenoh.Session) -> None:
    env = HoldingEnv()
    rig = Rig(session, env, rollout_steps=5, max_steps=15, publish_delay_s=0.2)
    summary = rig.run()
    assert len(env.actions) == 15  # no env step while waiting
    assert len(env.holds) == 2 and all(np.array_equal(h, [0.0]) for h in env.holds)
    assert summary["discarded_steps"] == 0 and summary["barrier_waits"] == 2
    assert 150 <= summary["barrier_wait_p50_ms"] <= summary["barrier_wait_max_ms"] < 5000


def test_discard_barrier_keeps_stepping_and_sends_nothing_of_it(session: zenoh.Session) -> None:
    env = StepEnv()
    rig = Rig(session, env, rollout_steps=5, max_steps=10, barrier="discard", publish_delay_s=0.1)
    summary = rig.run()
    assert summary["discarded_steps"] > 0
    assert len(env.actions) == 10 + summary["discarded_steps"]
    assert _versions(rig) == [0] * 5 + [1] * 5  # only the rollouts were sent


@pytest.mark.parametrize("command", ["stop", "estop"])
def test_stop_and_estop_end_a_barrier_wait_promptly(session: zenoh.Session, command: str) -> None:
    env = StepEnv()
    rig = Rig(session, env, rollout_steps=5, publish_delay_s=60.0)  # v1 never comes in time
    done = threading.Event()
    summary: dict[str, Any] = {}

    def run() -> None:
        summary.update(rig.run())
        done.set()

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + 10
    while rig.loop.rollouts < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)  # waiting at the barrier
    if command == "estop":
        rig.link.estop_at = time.perf_counter()
        rig.link.estop.set()
    rig.link.stop_requested.set()
    started = time.monotonic()
    assert done.wait(5)
    assert time.monotonic() - started < 1.0
    thread.join()
    if command == "estop":
        assert summary["estopped"] and summary["estop_reaction_ms"] is not None
        assert np.array_equal(env.actions[-1], [0.0])  # the safe action was the last thing sent
    assert len(env.actions) == 5 + (command == "estop")


def test_newer_weights_mid_rollout_end_it_and_the_old_version_is_never_used_again(
    session: zenoh.Session,
) -> None:
    env = StepEnv()
    rig = Rig(session, env, rollout_steps=6, max_steps=12)
    # the learner trained without this worker: v1 arrives during step 3 of the first rollout
    env.on_step = lambda n: rig._publish(1) if n == 3 else None
    summary = rig.run()
    versions = _versions(rig)
    assert versions[:3] == [0, 0, 0] and 0 not in versions[3:]
    assert summary["abandoned_rollouts"] == 1
    assert versions[3:9] == [1] * 6  # a whole rollout of v1 from the very next step


def test_pause_mid_rollout_records_the_safe_step_as_the_episode_end(session: zenoh.Session) -> None:
    env = StepEnv()
    rig = Rig(session, env, rollout_steps=6, max_steps=6)

    def pause_at(n: int) -> None:
        if n == 2:
            rig.link.paused.set()
            threading.Timer(0.1, rig.link.paused.clear).start()

    env.on_step = pause_at
    rig.run()
    assert env.actions[2].tolist() == [0.0]  # the third env step was the safe action
    batches = rig.batches()
    actions = np.concatenate([b.actions for b in batches])
    truncated = np.concatenate([b.truncated for b in batches])
    assert len(actions) == 6 and env.resets == 2
    assert truncated[2] and np.array_equal(actions[2], [0.0])  # the safe step ends the paused episode
    reports = [r for r in rig.sent if isinstance(r, EpisodeReport)]
    assert [r.length for r in reports] == [3] and rig.loop.episodes == 1  # reported once
    (report,) = reports
    assert report.reward_primary == report.episode_return and report.reward_penalty == 0.0
    # the safe step is in the continuity cost: 3 actions, the last the safe one, so 2 differences
    steps = [a.tolist() for a in env.actions[:3]]
    expected = float(np.mean(np.abs(np.diff(np.array(steps), axis=0))))
    assert report.mean_abs_action_diff == pytest.approx(expected, rel=1e-6)


def test_the_policy_sees_normalized_obs_and_the_transitions_carry_raw_ones(session: zenoh.Session) -> None:
    normalizer = ObsNormalizer(np.array([1.0, -1.0, 2.0], np.float32), np.full(3, 4.0, np.float32), 5.0, 1e-8)

    def weights(version: int) -> PolicyWeights:
        plain = ac_weights(version)
        arrays, config = to_weights(plain.arrays, plain.config, normalizer)
        return ac_weights(version, arrays=arrays, config=config)

    env = StepEnv()
    rig = Rig(session, env, rollout_steps=4, max_steps=4, sde_sample_freq=-1, make_weights=weights)
    summary = rig.run()
    assert summary["steps_total"] == 4
    batch = np.concatenate([b.observations for b in rig.batches()])
    assert batch[0][2] == 1.0  # raw: the first reset's third entry
    policy, matrix = rig.loop.policy, rig.loop.noise.exploration_matrix
    assert policy is not None and rig.loop.normalizer == normalizer
    actions = np.concatenate([b.actions for b in rig.batches()])
    np.testing.assert_allclose(actions, policy.sde_action(normalizer(batch), matrix), atol=1e-6)
    assert not np.allclose(actions, policy.sde_action(batch, matrix), atol=1e-3)


@pytest.mark.parametrize(
    ("reply", "settings", "error"),
    [
        (run_reply(4, -1), {"eval_between_episodes": True}, "--eval-between-episodes does not apply"),
        (run_reply(4, -1), {"sync_at_reset": True}, "--sync-at-reset does not apply"),
        (run_reply(4, -1), {"eval_every_episodes": 2}, "--eval-every-episodes does not apply"),
        (run_reply(0, -1), {}, "needs rollout_steps >= 1"),
        (run_reply(0, -1, algorithm="sac"), {}, "not 'sac'"),
    ],
)
def test_the_loop_refuses_what_it_cannot_run(
    session: zenoh.Session, reply: HelloReply, settings: dict[str, Any], error: str
) -> None:
    env = StepEnv()
    rig = Rig(session, env)
    with pytest.raises(ValueError, match=error):
        RolloutLoop(env, rig.link, reply, LoopSettings(**settings), threading.Event())
    rig.link.close(flush_timeout_s=0)


def test_an_evaluation_actor_runs_the_runs_protocol_with_the_mean_action(session: zenoh.Session) -> None:
    env = StepEnv()
    rig = Rig(session, env, make_weights=lambda v: ac_weights(v, num_timesteps=100 * v))
    rig.loop = RolloutLoop(
        env,
        rig.link,
        run_reply(5, -1, eval_every_steps=100, eval_episodes=2),
        LoopSettings(role="eval"),
        threading.Event(),
    )
    threading.Timer(0.2, rig._publish, (2,)).start()  # 200 steps: the second evaluation point
    threading.Timer(0.6, rig.link.stop_requested.set).start()
    summary = rig.run()
    reports = [r for r in rig.sent if isinstance(r, EpisodeReport)]
    assert not rig.batches() and summary["steps_total"] == 0  # evaluation sends no transitions
    assert [(r.deterministic, r.eval_at_step, r.length) for r in reports] == [(True, 200, EPISODE)] * 2
    assert summary["evaluations_run"] == 1  # version 0 (0 steps) is below the first point
    policy = rig.loop.policy
    assert policy is not None
    first = StepEnv()
    obs, _ = first.reset()
    expected = policy.predict_deterministic(obs)
    np.testing.assert_array_equal(env.actions[0], expected)


def test_recorded_actions_are_sb3_ppo_actions_for_the_same_matrix(session: zenoh.Session) -> None:
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO
    from steady_learner.on_policy.export import export_actor_critic

    env = StepEnv()
    model = PPO(
        "MlpPolicy",
        StepEnv(),
        use_sde=True,
        n_steps=8,
        batch_size=8,
        seed=3,
        device="cpu",
        policy_kwargs={"net_arch": [16]},
    )
    arrays, config = export_actor_critic(model)

    def weights(version: int) -> PolicyWeights:
        return ac_weights(version, arrays=arrays, config=config.to_dict())

    matrices: list[np.ndarray] = []
    rig = Rig(session, env, rollout_steps=8, sde_sample_freq=4, max_steps=16, make_weights=weights)
    env.on_step = lambda n: matrices.append(rig.loop.noise.exploration_matrix)
    rig.run()
    batches = rig.batches()
    obs = np.concatenate([b.observations for b in batches])
    actions = np.concatenate([b.actions for b in batches])
    assert len({id(m) for m in matrices}) == 4  # windows of 4 steps: 0-3, 4-7 in each rollout
    policy = model.policy
    for t in range(16):
        policy.action_dist.exploration_mat = torch.tensor(matrices[t])  # type: ignore[attr-defined]
        with torch.no_grad():
            sb3 = policy.get_distribution(torch.as_tensor(obs[t : t + 1])).get_actions().numpy()[0]
        assert_f32_close(actions[t], sb3)


def test_a_non_finite_step_ends_its_episode_with_a_truncated_stand_in(session: zenoh.Session) -> None:
    env = StepEnv()
    real_step = env.step

    def step(action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = real_step(action)
        return (obs * np.nan if len(env.actions) == 3 else obs), reward, terminated, truncated, info

    env.step = step  # type: ignore[method-assign]
    rig = Rig(session, env, rollout_steps=6, max_steps=6)
    summary = rig.run()
    batches = rig.batches()
    obs = np.concatenate([b.observations for b in batches])
    nxt = np.concatenate([b.next_observations for b in batches])
    rewards = np.concatenate([b.rewards for b in batches])
    truncated = np.concatenate([b.truncated for b in batches])
    assert len(obs) == 6 and np.isfinite(nxt).all()  # the rollout is whole and finite
    assert truncated[2] and rewards[2] == 0.0 and np.array_equal(nxt[2], obs[2])
    assert summary["non_finite_episodes"] == 1 and env.resets == 2
    assert np.array_equal(env.actions[3], [0.0])  # the safe action was held after the bad step


def test_a_paced_worker_keeps_its_rate_through_the_barrier(session: zenoh.Session) -> None:
    env = HoldingEnv()
    rig = Rig(session, env, rollout_steps=5, max_steps=10, publish_delay_s=0.1, control_hz=200.0)
    summary = rig.run()
    assert len(env.actions) == 10 and summary["barrier_waits"] == 1
    assert summary["barrier_wait_p50_ms"] >= 100.0
    # ticks went on at 200 Hz while the env was held: the run's rate stays the control rate
    assert 190.0 <= summary["achieved_hz"] <= 200.0 * 1.001
    reports = [r for r in rig.sent if isinstance(r, EpisodeReport)]
    assert reports and 190.0 <= reports[0].achieved_hz <= 200.0 * 1.001  # across the barrier too


def test_a_reseed_takes_effect_at_the_next_rollout_start(session: zenoh.Session) -> None:
    env = StepEnv()
    matrices: list[np.ndarray] = []
    rig = Rig(session, env, rollout_steps=5, sde_sample_freq=-1, max_steps=10)

    def step(n: int) -> None:
        matrices.append(rig.loop.noise.exploration_matrix)
        if n == 2:
            rig.link.reseed_to = 99

    env.on_step = step
    summary = rig.run()
    assert len({id(m) for m in matrices[:5]}) == 1  # the first rollout keeps its matrix
    assert summary["noise_seed"] == 99 and summary["noise_resamples"] == 1  # one draw since the reseed
    policy = rig.loop.policy
    assert policy is not None
    np.testing.assert_array_equal(matrices[5], policy.new_noise(99).resample())


def test_an_intervened_step_is_what_the_robot_did_and_is_flagged(session: zenoh.Session) -> None:
    class Person:
        def action(self, obs: np.ndarray, step: int) -> np.ndarray | None:
            return np.array([0.25], np.float32) if step in (1, 2) else None

    rig = Rig(session, StepEnv(), rollout_steps=5, max_steps=10, intervention=Person())
    summary = rig.run()
    batches = rig.batches()
    flags = np.concatenate([b.intervened_mask for b in batches])
    steps_in_episode = [t % EPISODE for t in range(len(flags))]
    assert flags.tolist() == [t in (1, 2) for t in steps_in_episode]
    recorded = np.concatenate([b.actions for b in batches])
    np.testing.assert_array_equal(recorded[flags], np.full((int(flags.sum()), 1), 0.25, np.float32))
    taken = np.array(rig.env.actions[: len(flags)])
    np.testing.assert_array_equal(taken[flags], recorded[flags])  # the robot got the person's action
    assert summary["intervened_steps"] == int(flags.sum()) and summary["takeovers"] == int(flags.sum()) // 2
