"""Parity: the learner's rollout buffer equals the one SB3's own collect_rollouts stores.

SB3's PPO(use_sde=True) collects rounds on a DummyVecEnv; a callback records, per env, what a worker
would send (observation, unclipped action, reward, true next observation, terminated, truncated). Those
go through the fragment collector and `fill_rollout_buffer` with the same policy, and every array of the
buffer must equal SB3's, over consecutive rounds (with a training step in between), on Pendulum with a
short time limit (truncation) and on a small env that also terminates.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecNormalize
from steady_learner.common.running_normalization import RunningNormalization
from steady_learner.on_policy.fragments import Fragment, FragmentCollector
from steady_learner.on_policy.rollout_buffer import (
    fill_rollout_buffer,
    normalize_round,
    normalized,
    stack_round,
)
from steady_shared.protocol.messages import TransitionBatch

from tests.float32 import assert_f32_close

N_ENVS = 3
N_STEPS = 5
ARRAYS = (
    "observations",
    "actions",
    "rewards",
    "episode_starts",
    "values",
    "log_probs",
    "returns",
    "advantages",
)


class Drift(gym.Env[np.ndarray, np.ndarray]):
    """A point pushed by the action; the episode terminates when it leaves [-1.5, 1.5] or after
    `end_at` steps (with a time limit of the same length: terminated and truncated at once)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, end_at: int = 0) -> None:
        self.x = 0.0
        self.end_at = end_at
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-0.5, 0.5))
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> Any:
        self.x += float(action[0])
        self.t += 1
        terminated = abs(self.x) > 1.5 or self.t == self.end_at
        return self._obs(), float(-(self.x**2)), terminated, False, {}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.x**2], dtype=np.float32)


class RawFlags(gym.Wrapper[Any, Any, Any, Any]):
    """Keeps the env's own truncated flag in info (DummyVecEnv only reports truncated-and-not-terminated)."""

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "raw_truncated": truncated}


def make_env(name: str, index: int) -> gym.Env[Any, Any]:
    """Env `index` of a run: time limits 5, 7, 10 (Pendulum) or 4, 5, 6 (Drift, env 0 also terminating
    at its limit), so that episodes end inside rounds, at a round's last step and across rounds."""
    if name == "Pendulum-v1":
        return RawFlags(TimeLimit(gym.make("Pendulum-v1").unwrapped, max_episode_steps=(5, 7, 10)[index]))
    return RawFlags(TimeLimit(Drift(end_at=4 if index == 0 else 0), max_episode_steps=4 + index))


class Recorder(BaseCallback):
    """Records each env's transitions as a worker would send them."""

    def __init__(self) -> None:
        super().__init__()
        self.steps: list[dict[str, np.ndarray]] = []

    def _on_step(self) -> bool:
        loc = self.locals
        infos, dones = loc["infos"], loc["dones"]
        next_obs = np.array(loc["new_obs"], dtype=np.float32, copy=True)
        truncated = np.array([info["raw_truncated"] for info in infos], bool)
        for i, done in enumerate(dones):
            if done:
                next_obs[i] = infos[i]["terminal_observation"]
        self.steps.append(
            {
                "obs": np.array(self.model._last_obs, dtype=np.float32, copy=True),
                "actions": np.array(loc["actions"], dtype=np.float32, copy=True),  # unclipped
                "rewards": np.array(loc["rewards"], dtype=np.float32, copy=True),  # before bootstrap
                "next_obs": next_obs,
                "terminated": np.asarray(dones, bool)
                & ~np.array([i["TimeLimit.truncated"] for i in infos], bool),
                "truncated": truncated,
            }
        )
        return True

    def batches(self, env: int, version: int, seq: int) -> list[TransitionBatch]:
        """The recorded round of `env` as two batches (3 + 2 transitions) of actor ``w<env>``."""
        rows = self.steps[-N_STEPS:]

        def col(name: str, a: int, b: int) -> np.ndarray:
            return np.stack([r[name][env] for r in rows[a:b]])

        out = []
        for i, (a, b) in enumerate(((0, 3), (3, N_STEPS))):
            out.append(
                TransitionBatch(
                    run_id="run",
                    actor_id=f"w{env}",
                    seq=seq + i,
                    policy_version=version,
                    observations=col("obs", a, b),
                    actions=col("actions", a, b),
                    rewards=col("rewards", a, b),
                    next_observations=col("next_obs", a, b),
                    terminated=col("terminated", a, b),
                    truncated=col("truncated", a, b),
                    incarnation=1,
                )
            )
        return out


def sb3_model(algo: type[OnPolicyAlgorithm], env_name: str, squash: bool) -> OnPolicyAlgorithm:
    venv = DummyVecEnv([functools.partial(make_env, env_name, i) for i in range(N_ENVS)])
    venv.seed(3)
    kwargs: dict[str, Any] = {"batch_size": 5, "n_epochs": 2} if algo is PPO else {}
    return algo(
        "MlpPolicy",
        venv,
        n_steps=N_STEPS,
        use_sde=True,
        sde_sample_freq=2,
        gamma=0.9,
        gae_lambda=0.8,
        policy_kwargs={"net_arch": {"pi": [8], "vf": [8, 8]}, "log_std_init": 0.5, "squash_output": squash},
        seed=0,
        device="cpu",
        **kwargs,
    )


def assert_same(ours: RolloutBuffer, theirs: dict[str, np.ndarray], where: str) -> None:
    for name in ARRAYS:
        assert_f32_close(getattr(ours, name), theirs[name], err_msg=f"{where}: {name}")


@pytest.mark.parametrize(
    ("algo", "env_name", "squash"),
    [(PPO, "Pendulum-v1", False), (PPO, "Drift", False), (PPO, "Drift", True), (A2C, "Pendulum-v1", False)],
)
def test_buffer_equals_sb3_collect_rollouts(
    algo: type[OnPolicyAlgorithm], env_name: str, squash: bool
) -> None:
    model = sb3_model(algo, env_name, squash)
    recorder = Recorder()
    _, callback = model._setup_learn(10_000, recorder)
    callback.on_training_start(locals(), globals())
    collector = FragmentCollector(rollout_steps=N_STEPS, n_workers=N_ENVS)
    seen = {"terminated": 0, "timeout": 0, "both": 0, "clipped": 0, "start_true": 0, "start_false": 0}
    for version in range(4):
        assert model.env is not None
        assert model.collect_rollouts(model.env, callback, model.rollout_buffer, N_STEPS)
        theirs = {name: getattr(model.rollout_buffer, name).copy() for name in ARRAYS}
        collector.open_round(version)
        for env in reversed(range(N_ENVS)):  # arrival order does not matter
            for batch in recorder.batches(env, version, seq=2 * version):
                collector.add(batch, now=float(version))
        assert collector.round_ready(float(version))
        taken = collector.take_round()
        assert [f.actor_id for f in taken.fragments] == [f"w{i}" for i in range(N_ENVS)]
        arrays = stack_round(taken.fragments)
        ours = fill_rollout_buffer(model, arrays)
        assert_same(ours, theirs, f"round {version}")
        seen["terminated"] += int(arrays.terminated.sum())
        seen["timeout"] += int((arrays.truncated & ~arrays.terminated).sum())
        seen["both"] += int((arrays.truncated & arrays.terminated).sum())
        seen["clipped"] += int((np.abs(arrays.actions) > 1.0).sum()) if env_name == "Drift" else 0
        if version > 0:
            seen["start_true"] += int(arrays.episode_start.sum())
            seen["start_false"] += int((~arrays.episode_start).sum())
        model.train()  # the next round is collected and recomputed with the updated policy
    assert seen["timeout"] > 0
    assert seen["start_true"] > 0 and seen["start_false"] > 0
    if env_name == "Drift":
        assert seen["terminated"] > 0 and seen["both"] > 0
        assert seen["clipped"] > 0 or squash


def test_normalized_applies_obs_and_reward_changes() -> None:
    model = sb3_model(PPO, "Drift", False)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(N_STEPS, 2, 2)).astype(np.float32)
    frags = [
        Fragment(
            actor_id=f"w{k}",
            incarnation=1,
            version=0,
            observations=obs[:, k],
            actions=np.zeros((N_STEPS, 1), np.float32),
            rewards=np.ones(N_STEPS, np.float32),
            next_observations=obs[:, k] + 1,
            terminated=np.zeros(N_STEPS, bool),
            truncated=np.zeros(N_STEPS, bool),
            episode_start=True,
            intervened=np.zeros(N_STEPS, bool),
        )
        for k in range(2)
    ]
    raw = stack_round(frags)
    scaled = normalized(raw, obs=lambda x: x * 2, rewards=np.full((N_STEPS, 2), 0.5, np.float32))
    np.testing.assert_array_equal(scaled.observations, raw.observations * 2)
    np.testing.assert_array_equal(scaled.next_observations, raw.next_observations * 2)
    assert (scaled.rewards == 0.5).all() and scaled.actions is raw.actions
    buffer = fill_rollout_buffer(model, scaled)
    np.testing.assert_array_equal(buffer.observations, raw.observations * 2)
    with pytest.raises(ValueError, match="shape"):
        normalized(raw, rewards=np.zeros(3, np.float32))


def test_stack_round_refuses_empty_and_ragged() -> None:
    with pytest.raises(ValueError, match="at least one"):
        stack_round([])
    short = Fragment(
        actor_id="w0",
        incarnation=1,
        version=0,
        observations=np.zeros((2, 2), np.float32),
        actions=np.zeros((2, 1), np.float32),
        rewards=np.zeros(2, np.float32),
        next_observations=np.zeros((2, 2), np.float32),
        terminated=np.zeros(2, bool),
        truncated=np.zeros(2, bool),
        episode_start=True,
        intervened=np.zeros(2, bool),
    )
    long = Fragment(**{**short.__dict__, "rewards": np.zeros(3, np.float32)})
    with pytest.raises(ValueError, match="equally long"):
        stack_round([short, long])


class DeferredObsStats(RunningMeanStd):
    """VecNormalize's obs_rms with Steady's one documented difference: updates wait for the round's end,
    and the observation a round's last step returned counts with the next round."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        super().__init__(shape=shape)
        self.pending: list[np.ndarray] = []

    def update(self, arr: np.ndarray) -> None:
        self.pending.append(np.array(arr, copy=True))

    def end_round(self) -> None:
        *counted, last = self.pending
        for rows in counted:
            RunningMeanStd.update(self, rows)
        self.pending = [last]


class RawRecorder(VecEnvWrapper):
    """Below VecNormalize: each env's raw observation, reward, true next observation and flags."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.last_obs: np.ndarray | None = None
        self.steps: list[dict[str, np.ndarray]] = []

    def reset(self) -> Any:
        self.last_obs = np.array(self.venv.reset(), dtype=np.float32, copy=True)
        return self.last_obs

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        assert self.last_obs is not None
        next_obs = np.array(obs, dtype=np.float32, copy=True)
        for i, done in enumerate(dones):
            if done:
                next_obs[i] = infos[i]["terminal_observation"]
        timeout = np.array([info.get("TimeLimit.truncated", False) for info in infos], bool)
        self.steps.append(
            {
                "obs": self.last_obs,
                "rewards": np.array(rewards, dtype=np.float32, copy=True),
                "next_obs": next_obs,
                "terminated": np.asarray(dones, bool) & ~timeout,
                "truncated": np.array([info["raw_truncated"] for info in infos], bool),
            }
        )
        self.last_obs = np.array(obs, dtype=np.float32, copy=True)
        return obs, rewards, dones, infos


class Actions(BaseCallback):
    """Records the unclipped actions; at each rollout start normalizes the observation the rollout
    starts from with the statistics of this round, as a Steady worker holding the new version does
    (SB3 keeps it normalized with the statistics of the step that returned it)."""

    def __init__(self, venv: VecNormalize) -> None:
        super().__init__()
        self.venv = venv
        self.actions: list[np.ndarray] = []

    def _on_rollout_start(self) -> None:
        self.model._last_obs = self.venv.normalize_obs(self.venv.get_original_obs())

    def _on_step(self) -> bool:
        self.actions.append(np.array(self.locals["actions"], dtype=np.float32, copy=True))
        return True


@pytest.mark.parametrize("env_name", ["Pendulum-v1", "Drift"])
def test_normalized_buffer_equals_vecnormalize_with_stats_frozen_per_round(env_name: str) -> None:
    """With `normalize`, the buffer equals SB3's under VecNormalize except for the documented difference
    (docs/architecture.md, "Normalization"): observation statistics frozen during a round."""
    raw = RawRecorder(DummyVecEnv([functools.partial(make_env, env_name, i) for i in range(N_ENVS)]))
    raw.seed(5)
    venv = VecNormalize(raw, gamma=0.9, clip_obs=3.0, clip_reward=2.0)
    obs_dim = 3 if env_name == "Pendulum-v1" else 2
    deferred = DeferredObsStats((obs_dim,))
    venv.obs_rms = deferred  # type: ignore[assignment]
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=N_STEPS,
        batch_size=5,
        n_epochs=2,
        use_sde=True,
        gamma=0.9,
        gae_lambda=0.8,
        policy_kwargs={"net_arch": [8], "log_std_init": 0.5},
        seed=0,
        device="cpu",
    )
    actions = Actions(venv)
    _, callback = model._setup_learn(10_000, actions)
    callback.on_training_start(locals(), globals())
    ours = RunningNormalization(obs_dim, clip_obs=3.0, clip_reward=2.0, gamma=0.9, epsilon=venv.epsilon)
    ids = [f"w{i}" for i in range(N_ENVS)]
    for version in range(4):
        assert model.collect_rollouts(venv, callback, model.rollout_buffer, N_STEPS)
        deferred.end_round()
        theirs = {name: getattr(model.rollout_buffer, name).copy() for name in ARRAYS}
        rows = raw.steps[-N_STEPS:]
        fragments = [
            Fragment(
                actor_id=ids[k],
                incarnation=1,
                version=version,
                observations=np.stack([r["obs"][k] for r in rows]),
                actions=np.stack([a[k] for a in actions.actions[-N_STEPS:]]),
                rewards=np.stack([r["rewards"][k] for r in rows]),
                next_observations=np.stack([r["next_obs"][k] for r in rows]),
                terminated=np.stack([r["terminated"][k] for r in rows]),
                truncated=np.stack([r["truncated"][k] for r in rows]),
                episode_start=version == 0
                or bool(raw.steps[-N_STEPS - 1]["terminated"][k] or raw.steps[-N_STEPS - 1]["truncated"][k]),
                intervened=np.zeros(N_STEPS, bool),
            )
            for k in range(N_ENVS)
        ]
        arrays = stack_round(fragments)
        buffer = fill_rollout_buffer(model, normalize_round(arrays, ids, ours))
        assert_same(buffer, theirs, f"round {version}")
        if version > 0:  # the statistics moved: normalization changes what is stored
            assert np.abs(buffer.observations - arrays.observations).max() > 0.1
        model.train()
    np.testing.assert_allclose(ours.obs_rms.mean, deferred.mean, rtol=1e-6)
    np.testing.assert_allclose(ours.ret_rms.var, venv.ret_rms.var, rtol=1e-6)
