"""steady_learner.common.running_normalization against SB3's VecNormalize, checkpoints, and SAC
sampling through it."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.running_mean_std import RunningMeanStd as SB3RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from steady_learner.common.running_normalization import FILE, RunningNormalization, from_spec
from steady_learner.common.spaces import SpacesOnlyEnv
from steady_shared.params.normalize import NORMALIZE_KEYS, normalize, normalize_spec
from steady_shared.policies.obs_normalization import MEAN, VAR, split_normalization

OBS_DIM = 3
GAMMA = 0.9
SETTINGS: dict[str, Any] = {"gamma": GAMMA, "clip_reward": 1.5, "clip_obs": 5.0, "epsilon": 1e-8}


class _RandomEnv(gym.Env[np.ndarray, np.ndarray]):
    """Random observations (not centred), rewards of varying scale, terminations and truncations."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def _obs(self) -> np.ndarray:
        return self._rng.normal([1.0, -4.0, 20.0], [0.5, 3.0, 8.0]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        return self._obs(), {}

    def step(self, action: np.ndarray) -> Any:
        reward = float(self._rng.normal(-1.0, 3.0)) * (15.0 if self._rng.random() < 0.05 else 1.0)
        u = self._rng.random()
        return self._obs(), reward, bool(u < 0.08), bool(0.08 <= u < 0.13), {}


def _original_obs(venv: VecNormalize) -> np.ndarray:
    obs = venv.get_original_obs()
    assert isinstance(obs, np.ndarray)
    return obs


def _sb3_run(n_envs: int, n_steps: int) -> dict[str, Any]:
    """Step SB3's VecNormalize over a DummyVecEnv of _RandomEnv and record what it saw and gave."""
    venv = VecNormalize(DummyVecEnv([partial(_RandomEnv, 100 + i) for i in range(n_envs)]), **SETTINGS)
    first = venv.reset()
    assert isinstance(first, np.ndarray)
    observations = [_original_obs(venv)]  # obs_t: what the action at step t was chosen from
    raw_rewards, dones, normalized, before_last = [], [], [], None
    for t in range(n_steps):
        if t == n_steps - 1:
            before_last = venv.obs_rms.copy()
        _, reward, done, _ = venv.step(np.zeros((n_envs, 1), np.float32))
        raw_rewards.append(venv.get_original_reward())
        dones.append(done.copy())
        normalized.append(reward)
        observations.append(_original_obs(venv))
    return {
        "venv": venv,
        "observations": np.stack(observations[:-1]),  # [n_steps, K, obs_dim] as fragments carry them
        "rewards": np.stack(raw_rewards),
        "dones": np.stack(dones),
        "normalized": np.stack(normalized),
        "obs_rms_before_last_step": before_last,
    }


def _assert_rms_equal(ours: Any, theirs: SB3RunningMeanStd) -> None:
    np.testing.assert_array_equal(ours.mean, theirs.mean)
    np.testing.assert_array_equal(ours.var, theirs.var)
    assert ours.count == theirs.count


# -- on-policy rounds ------------------------------------------------------------------------------
def test_round_rewards_and_stats_equal_vec_normalize_with_several_envs() -> None:
    k, n_steps, round_steps = 3, 60, 20
    sb3 = _sb3_run(k, n_steps)
    assert sb3["dones"].sum() >= 5  # the sequence has episode ends inside and across rounds
    assert (np.abs(sb3["normalized"]) == SETTINGS["clip_reward"]).any()  # and clipped rewards
    norm = RunningNormalization(OBS_DIM, **SETTINGS)
    workers = ["w0", "w1", "w2"]
    out = []
    for start in range(0, n_steps, round_steps):
        rounds = slice(start, start + round_steps)
        out.append(norm.normalize_round_rewards(workers, sb3["rewards"][rounds], sb3["dones"][rounds]))
        norm.update_obs_round(sb3["observations"][rounds])
    got = np.concatenate(out)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, sb3["normalized"], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(got, sb3["normalized"])  # in fact bit for bit
    venv = sb3["venv"]
    _assert_rms_equal(norm.ret_rms, venv.ret_rms)
    np.testing.assert_array_equal([norm.returns[w] for w in workers], venv.returns)
    # the fragments' obs lag SB3's by one step: SB3 also counted the obs the last step returned
    _assert_rms_equal(norm.obs_rms, sb3["obs_rms_before_last_step"])
    obs = np.random.default_rng(0).normal(0, 30, (20, OBS_DIM)).astype(np.float32)
    venv.obs_rms.mean, venv.obs_rms.var = norm.obs_rms.mean.copy(), norm.obs_rms.var.copy()
    np.testing.assert_array_equal(norm.normalize_obs(obs), venv.normalize_obs(obs))


def test_a_worker_missing_a_round_keeps_its_return() -> None:
    norm = RunningNormalization(OBS_DIM, **SETTINGS)
    norm.normalize_round_rewards(["a", "b"], np.ones((3, 2), np.float32), np.zeros((3, 2), bool))
    kept = norm.returns["b"]
    norm.normalize_round_rewards(["a"], np.ones((3, 1), np.float32), np.zeros((3, 1), bool))
    assert norm.returns["b"] == kept == pytest.approx(1 + GAMMA + GAMMA**2)
    assert norm.returns["a"] == pytest.approx(sum(GAMMA**i for i in range(6)))
    norm.reset_returns("a")
    assert "a" not in norm.returns


def test_round_input_checks() -> None:
    norm = RunningNormalization(OBS_DIM)
    ok, done = np.zeros((4, 2), np.float32), np.zeros((4, 2), bool)
    with pytest.raises(ValueError, match="worker_ids"):
        norm.normalize_round_rewards(["a"], ok, done)
    with pytest.raises(ValueError, match="worker_ids"):
        norm.normalize_round_rewards(["a", "a"], ok, done)
    with pytest.raises(ValueError, match="dones has shape"):
        norm.normalize_round_rewards(["a", "b"], ok, done[:3])
    with pytest.raises(ValueError, match="bool"):
        norm.normalize_round_rewards(["a", "b"], ok, done.astype(np.float32))
    with pytest.raises(ValueError, match="NaN"):
        norm.normalize_round_rewards(["a", "b"], np.full((4, 2), np.nan, np.float32), done)
    with pytest.raises(ValueError, match="observations have shape"):
        norm.update_obs_round(np.zeros((4, OBS_DIM)))
    with pytest.raises(ValueError, match="NaN"):
        norm.update_obs(np.full((2, OBS_DIM), np.inf))
    assert norm.ret_rms.count == 1e-4 and norm.obs_rms.count == 1e-4  # nothing was counted
    for bad in ({"clip_obs": 0.0}, {"gamma": 1.5}, {"epsilon": -1.0}, {"norm_obs": 1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RunningNormalization(OBS_DIM, **bad)


def test_flags_off_leave_values_and_stats_alone() -> None:
    norm = RunningNormalization(OBS_DIM, norm_obs=False, norm_reward=False)
    rewards = np.array([[5.0], [-7.0]], np.float32)
    np.testing.assert_array_equal(
        norm.normalize_round_rewards(["a"], rewards, np.zeros((2, 1), bool)), rewards
    )
    norm.update_obs(np.ones((2, OBS_DIM), np.float32))
    assert norm.ret_rms.count == norm.obs_rms.count == 1e-4
    assert norm.frozen is None and norm.freeze() is None
    obs = np.full((2, OBS_DIM), 40.0, np.float32)
    np.testing.assert_array_equal(norm.normalize_obs(obs), obs)
    np.testing.assert_array_equal(norm.normalize_obs_frozen(obs), obs)
    arrays, config = norm.attach({"w": np.ones(1, np.float32)}, {"k": 1})
    assert set(arrays) == {"w"} and config == {"k": 1}


# -- frozen statistics (what actors get) -------------------------------------------------------------
def test_frozen_stats_change_only_at_freeze_and_travel_in_the_weights() -> None:
    norm = RunningNormalization(OBS_DIM, clip_obs=5.0)
    obs = np.array([[1.0, 2.0, 3.0]], np.float32)
    initial = norm.normalize_obs_frozen(obs)
    np.testing.assert_allclose(initial, obs, rtol=1e-7)  # v0 ships mean 0, var 1
    norm.update_obs(np.random.default_rng(1).normal(10, 2, (50, OBS_DIM)).astype(np.float32))
    np.testing.assert_array_equal(norm.normalize_obs_frozen(obs), initial)  # still version v's stats
    assert not np.array_equal(norm.normalize_obs(obs), initial)  # current stats moved (SAC sampling)
    shipped = norm.freeze()
    assert shipped is not None
    arrays, config = norm.attach({"w": np.ones(1, np.float32)}, {"k": 1})
    received, policy_arrays, policy_config = split_normalization(arrays, config, obs_dim=OBS_DIM)
    assert received == shipped and set(policy_arrays) == {"w"} and policy_config == {"k": 1}
    np.testing.assert_array_equal(arrays[MEAN], norm.obs_rms.mean.astype(np.float32))
    np.testing.assert_array_equal(arrays[VAR], norm.obs_rms.var.astype(np.float32))
    np.testing.assert_array_equal(received(obs), norm.normalize_obs_frozen(obs))  # actor == learner


# -- off-policy (SAC) worker updates -----------------------------------------------------------------
def test_sac_reward_stats_equal_vec_normalize_with_one_env() -> None:
    sb3 = _sb3_run(1, 50)
    norm = RunningNormalization(OBS_DIM, **SETTINGS)
    for chunk in np.array_split(np.arange(50), [7, 8, 30]):  # batches of any size
        norm.update_rewards("a", sb3["rewards"][chunk, 0], sb3["dones"][chunk, 0])
    venv = sb3["venv"]
    _assert_rms_equal(norm.ret_rms, venv.ret_rms)
    assert norm.returns["a"] == venv.returns[0]
    raw = sb3["rewards"].reshape(-1, 1)
    np.testing.assert_array_equal(norm.normalize_reward(raw), venv.normalize_reward(raw))


def test_sac_workers_interleaved_give_the_statistics_of_a_k_env_vec_normalize() -> None:
    sb3 = _sb3_run(3, 40)
    norm = RunningNormalization(OBS_DIM, **SETTINGS)
    for start in (0, 10, 25):  # each worker's batches arrive on their own
        for k in (2, 0, 1):
            stop = {0: 10, 10: 25, 25: 40}[start]
            norm.update_rewards(f"w{k}", sb3["rewards"][start:stop, k], sb3["dones"][start:stop, k])
    venv = sb3["venv"]
    np.testing.assert_allclose(norm.ret_rms.mean, venv.ret_rms.mean, rtol=1e-9)
    np.testing.assert_allclose(norm.ret_rms.var, venv.ret_rms.var, rtol=1e-9)
    assert norm.ret_rms.count == pytest.approx(venv.ret_rms.count) == pytest.approx(1e-4 + 120)


def test_add_transitions_is_update_obs_then_update_rewards_and_checks_first() -> None:
    rng = np.random.default_rng(4)
    obs = rng.normal(3, 2, (9, OBS_DIM)).astype(np.float32)
    rewards = rng.normal(0, 4, 9).astype(np.float32)
    dones = np.arange(9) % 4 == 3
    one, two = RunningNormalization(OBS_DIM, **SETTINGS), RunningNormalization(OBS_DIM, **SETTINGS)
    one.add_transitions("a", obs, rewards, dones)
    two.update_obs(obs)
    two.update_rewards("a", rewards, dones)
    assert one.incarnations == {"a": 0}
    two.incarnations["a"] = 0
    assert one.state_dict() == two.state_dict() and one.obs_rms.count > 9
    bad_rewards = rewards.copy()
    bad_rewards[5] = np.nan
    for args in ((obs, bad_rewards, dones), (obs[:8], rewards, dones), (obs, rewards, dones.astype(int))):
        with pytest.raises(ValueError):
            one.add_transitions("a", *args)
    assert one.state_dict() == two.state_dict()  # a refused batch counted nothing


def test_add_transitions_restarts_the_return_of_a_new_incarnation() -> None:
    norm = RunningNormalization(OBS_DIM, **SETTINGS)
    obs, no_end = np.zeros((2, OBS_DIM), np.float32), np.zeros(2, bool)
    norm.add_transitions("a", obs, np.ones(2, np.float32), no_end, incarnation=7)
    norm.add_transitions("a", obs, np.ones(2, np.float32), no_end, incarnation=7)
    assert norm.returns["a"] == pytest.approx(sum(GAMMA**i for i in range(4)))
    norm.add_transitions("a", obs, np.ones(2, np.float32), no_end, incarnation=9)
    assert norm.returns["a"] == pytest.approx(1 + GAMMA)
    assert norm.incarnations == {"a": 9}


def test_accepts_the_hyperparameters_normalize_spec() -> None:
    spec = normalize_spec(normalize({"norm_reward": False, "clip_obs": 3.0}), 0.95)
    assert spec is not None
    norm = RunningNormalization(OBS_DIM, **spec.to_dict())
    assert (norm.norm_obs, norm.norm_reward, norm.clip_obs, norm.gamma) == (True, False, 3.0, 0.95)
    assert set(NORMALIZE_KEYS) == set(norm.state_dict()["settings"]) - {"obs_dim"}
    built = from_spec(spec, (OBS_DIM,))
    assert built is not None and built.state_dict() == norm.state_dict()
    assert from_spec(None, (OBS_DIM,)) is None
    with pytest.raises(ValueError, match="flat"):
        from_spec(spec, (2, 2))


class _SpyNormalization(RunningNormalization):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.obs_calls: list[np.ndarray] = []
        self.reward_calls: list[np.ndarray] = []

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        self.obs_calls.append(np.array(obs))
        return super().normalize_obs(obs)

    def normalize_reward(self, reward: np.ndarray) -> np.ndarray:
        self.reward_calls.append(np.array(reward))
        return super().normalize_reward(reward)


def _tiny_sac() -> SAC:
    box = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
    act = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    model = SAC(
        "MlpPolicy",
        SpacesOnlyEnv(box, act),
        buffer_size=64,
        batch_size=4,
        learning_starts=0,
        use_sde=True,
        policy_kwargs={"net_arch": [8]},
        device="cpu",
        seed=0,
    )
    model.set_logger(configure(None, []))
    return model


def test_sac_train_samples_through_vec_normalize_env(tmp_path: Path) -> None:
    model = _tiny_sac()
    rng = np.random.default_rng(2)
    raw_obs = rng.normal(50.0, 10.0, (12, 1, OBS_DIM)).astype(np.float32)  # far from N(0, 1)
    raw_next = rng.normal(50.0, 10.0, (12, 1, OBS_DIM)).astype(np.float32)
    raw_rewards = rng.normal(100.0, 5.0, (12, 1)).astype(np.float32)
    for i in range(12):
        model.replay_buffer.add(  # type: ignore[union-attr]
            raw_obs[i], raw_next[i], np.zeros((1, 1), np.float32), raw_rewards[i], np.array([False]), [{}]
        )
    norm = _SpyNormalization(OBS_DIM, gamma=model.gamma)
    norm.add_transitions("a", raw_obs[:, 0], raw_rewards[:, 0], np.zeros(12, bool))
    norm.install(model)
    assert model.get_vec_normalize_env() is norm
    before = [p.detach().clone() for p in model.critic.parameters()]

    model.train(gradient_steps=1, batch_size=4)

    assert len(norm.obs_calls) == 2 and len(norm.reward_calls) == 1  # obs, next_obs, reward
    raw_rows = {tuple(r) for r in np.concatenate([raw_obs[:, 0], raw_next[:, 0]])}
    for call in norm.obs_calls:
        assert call.shape == (4, OBS_DIM) and all(tuple(row) in raw_rows for row in call)
    assert norm.reward_calls[0].shape == (4, 1) and set(norm.reward_calls[0][:, 0]) <= set(raw_rewards[:, 0])
    after = list(model.critic.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    assert all(torch.isfinite(a).all() for a in after)

    # what SAC trained on is the normalized data (same indices drawn with the same numpy seed)
    as_env: Any = norm  # SB3 types the argument as VecNormalize; it only calls the two methods
    np.random.seed(5)
    normalized = model.replay_buffer.sample(4, env=as_env)  # type: ignore[union-attr]
    np.random.seed(5)
    raw = model.replay_buffer.sample(4)  # type: ignore[union-attr]
    np.testing.assert_array_equal(
        normalized.observations.numpy(), norm.normalize_obs(raw.observations.numpy())
    )
    np.testing.assert_array_equal(normalized.rewards.numpy(), norm.normalize_reward(raw.rewards.numpy()))
    assert np.abs(normalized.observations.numpy()).max() < 5.0  # normalized, where raw obs are ~50

    # SB3 does not save _vec_normalize_env with the model: a loaded model needs it set again
    model.save(tmp_path / "model.zip")
    assert SAC.load(tmp_path / "model.zip", device="cpu")._vec_normalize_env is None


# -- checkpoints ---------------------------------------------------------------------------------------
def _trained() -> RunningNormalization:
    sb3 = _sb3_run(2, 30)
    norm = RunningNormalization(OBS_DIM, **SETTINGS)
    norm.normalize_round_rewards(["a", "b"], sb3["rewards"][:15], sb3["dones"][:15])
    norm.update_obs_round(sb3["observations"][:15])
    norm.freeze()
    norm.update_obs_round(sb3["observations"][15:])  # current stats ahead of the frozen ones
    norm.add_transitions("c", sb3["observations"][:, 0], sb3["rewards"][:, 0], sb3["dones"][:, 0], 3)
    return norm


def test_checkpoint_round_trip_continues_identically(tmp_path: Path) -> None:
    original = _trained()
    path = original.save(tmp_path)
    assert path == tmp_path / FILE and path.name == "normalization.json"
    restored = RunningNormalization(OBS_DIM, **SETTINGS)
    restored.load(tmp_path)
    assert restored.state_dict() == original.state_dict()
    assert restored.frozen == original.frozen
    obs = np.random.default_rng(3).normal(0, 10, (5, OBS_DIM)).astype(np.float32)
    np.testing.assert_array_equal(restored.normalize_obs_frozen(obs), original.normalize_obs_frozen(obs))
    np.testing.assert_array_equal(restored.normalize_obs(obs), original.normalize_obs(obs))
    rewards, dones = np.linspace(-3, 3, 8, dtype=np.float32).reshape(4, 2), np.eye(4, 2, dtype=bool)
    np.testing.assert_array_equal(
        restored.normalize_round_rewards(["a", "b"], rewards, dones),
        original.normalize_round_rewards(["a", "b"], rewards, dones),
    )
    assert restored.state_dict() == original.state_dict()


def test_checkpoint_with_other_settings_is_refused(tmp_path: Path) -> None:
    _trained().save(tmp_path)
    other = RunningNormalization(OBS_DIM, **{**SETTINGS, "gamma": 0.99})
    with pytest.raises(ValueError, match="settings"):
        other.load(tmp_path)
    with pytest.raises(ValueError, match="settings"):
        RunningNormalization(OBS_DIM + 1, **SETTINGS).load(tmp_path)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda s: s.update(format=2), "format"),
        (lambda s: s["obs_rms"].update(var=[1.0, -1.0, 1.0]), "obs_rms"),
        (lambda s: s["obs_rms"].update(mean=[0.0, 0.0]), "obs_rms"),
        (lambda s: s["obs_rms"].update(count=0.0), "obs_rms.count"),
        (lambda s: s["ret_rms"].update(mean="x"), "ret_rms"),
        (lambda s: s["ret_rms"].pop("count"), "ret_rms"),
        (lambda s: s.update(returns={"a": "x"}), "returns"),
        (lambda s: s.update(returns=[1.0]), "returns"),
        (lambda s: s.update(incarnations={"c": -1}), "incarnations"),
        (lambda s: s.pop("incarnations"), "incarnations"),
        (lambda s: s.update(frozen=None), "frozen"),
        (lambda s: s["frozen"].update(var=[1.0, float("nan"), 1.0]), "frozen"),
        (lambda s: s["frozen"].update(mean=[1.0]), "frozen"),
    ],
)
def test_malformed_checkpoint_is_refused_naming_the_field(tmp_path: Path, edit: Any, field: str) -> None:
    state = _trained().state_dict()
    edit(state)
    (tmp_path / FILE).write_text(json.dumps(state), encoding="utf-8")
    fresh = RunningNormalization(OBS_DIM, **SETTINGS)
    with pytest.raises(ValueError, match=field) as info:
        fresh.load(tmp_path)
    assert str(tmp_path / FILE) in str(info.value)
    assert fresh.obs_rms.count == 1e-4  # nothing half-loaded


def test_unreadable_checkpoint_names_the_file(tmp_path: Path) -> None:
    norm = RunningNormalization(OBS_DIM)
    with pytest.raises(ValueError, match="unreadable"):
        norm.load(tmp_path)
    (tmp_path / FILE).write_text("{not json", encoding="utf-8")
    with pytest.raises(ValueError, match=FILE):
        norm.load(tmp_path)
