"""A SAC run with ``normalize``: SACAlgorithm keeps raw rows in its replay buffer, samples them through
its running statistics, ships the frozen statistics with its weights and keeps them in its checkpoint."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from steady_learner.common.running_normalization import FILE, SB3_FILE
from steady_learner.sac.algorithm import SACAlgorithm
from steady_learner.settings import LearnerSettings
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import SACParams
from steady_shared.policies.obs_normalization import MEAN, VAR, split_normalization
from steady_shared.protocol.messages import BoxSpace, TransitionBatch
from steady_shared.zenoh.session import ZenohSettings

OBS = BoxSpace.of(np.full(3, -np.inf, np.float32), np.full(3, np.inf, np.float32))
ACT = BoxSpace.of(np.full(1, -1.0, np.float32), np.full(1, 1.0, np.float32))
ZOO = {"learning_starts": 0, "batch_size": 4, "train_freq": 1, "gradient_steps": 1, "buffer_size": 100}


def _algorithm(
    tmp_path: Path, normalize: object, spaces: tuple[BoxSpace, BoxSpace] = (OBS, ACT)
) -> SACAlgorithm:
    settings = LearnerSettings(run_id="r", run_dir=tmp_path, zenoh=ZenohSettings())
    params = SACParams.from_zoo({**ZOO, "normalize": normalize, "policy_kwargs": "dict(net_arch=[8])"})
    algorithm = SACAlgorithm(settings, params, Exploration.parse("gsde"))
    algorithm.build(*spaces)
    return algorithm


def _batch(rng: np.random.Generator, seq: int, n: int = 10, incarnation: int = 1) -> TransitionBatch:
    return TransitionBatch(
        run_id="r",
        actor_id="a0",
        seq=seq,
        policy_version=-1,
        observations=rng.normal(50.0, 10.0, (n, 3)).astype(np.float32),
        actions=rng.uniform(-1, 1, (n, 1)).astype(np.float32),
        rewards=rng.normal(100.0, 5.0, n).astype(np.float32),
        next_observations=rng.normal(50.0, 10.0, (n, 3)).astype(np.float32),
        terminated=np.arange(n) == n - 1,
        truncated=np.zeros(n, bool),
        incarnation=incarnation,
    )


def test_sac_with_normalize_trains_on_normalized_samples_and_ships_the_stats(tmp_path: Path) -> None:
    algorithm = _algorithm(tmp_path, True)
    model, norm = algorithm.model, algorithm._normalization
    assert model is not None and norm is not None and model.get_vec_normalize_env() is norm
    rng = np.random.default_rng(0)
    batch = _batch(rng, 0)
    assert algorithm.add(batch, 0) == batch.size
    buffer = model.replay_buffer
    assert buffer is not None
    np.testing.assert_array_equal(buffer.observations[: batch.size, 0], batch.observations)  # raw rows
    assert norm.obs_rms.count == 1e-4 + batch.size and norm.ret_rms.count == 1e-4 + batch.size
    sample = buffer.sample(4, env=model.get_vec_normalize_env())
    assert np.abs(sample.observations.numpy()).max() < 5.0  # normalized (raw ones are about 50)
    assert algorithm.train(0.0)

    arrays, config = algorithm.export()
    shipped, policy_arrays, _ = split_normalization(arrays, config, obs_dim=3)
    assert shipped is not None and shipped == norm.frozen
    np.testing.assert_array_equal(arrays[MEAN], norm.obs_rms.mean.astype(np.float32))
    np.testing.assert_array_equal(arrays[VAR], norm.obs_rms.var.astype(np.float32))
    assert MEAN not in policy_arrays


def test_sac_without_normalize_ships_no_stats(tmp_path: Path) -> None:
    algorithm = _algorithm(tmp_path, False)
    assert algorithm.model is not None and algorithm.model.get_vec_normalize_env() is None
    arrays, config = algorithm.export()
    assert split_normalization(arrays, config)[0] is None


def test_sac_checkpoint_keeps_the_stats_and_installs_them_again(tmp_path: Path) -> None:
    algorithm = _algorithm(tmp_path / "a", True)
    rng = np.random.default_rng(1)
    algorithm.add(_batch(rng, 0), 0)
    algorithm.export()
    state = algorithm.save(tmp_path / "ckpt")
    assert (tmp_path / "ckpt" / FILE).is_file()
    norm = algorithm._normalization
    assert norm is not None

    resumed = SACAlgorithm(algorithm.settings, algorithm.params, algorithm.exploration)
    resumed.restore(tmp_path / "ckpt", OBS, ACT, state, algorithm.num_timesteps)
    again = resumed._normalization
    assert again is not None and again.state_dict() == norm.state_dict()
    assert resumed.model is not None and resumed.model.get_vec_normalize_env() is again
    later = _batch(rng, 1, incarnation=2)  # the actor restarted: its return starts again
    resumed.add(later, 1)
    assert again.incarnations == {"a0": 2}


def test_a_normalize_checkpoint_runs_in_plain_sb3_with_its_vecnormalize_pkl(tmp_path: Path) -> None:
    """The checkpoint's vecnormalize.pkl is SB3's own VecNormalize with the run's statistics: RL Zoo's
    enjoy (VecNormalize.load, then the model.zip) evaluates the checkpoint with nothing of Steady."""
    pendulum = gym.make("Pendulum-v1")
    spaces = tuple(BoxSpace.of(s.low, s.high) for s in (pendulum.observation_space, pendulum.action_space))
    algorithm = _algorithm(tmp_path / "a", {"norm_obs": True, "norm_reward": True, "clip_obs": 5.0}, spaces)
    rng = np.random.default_rng(2)
    for seq in range(3):
        algorithm.add(_batch(rng, seq), seq)
    assert algorithm.train(0.0)
    algorithm.save(tmp_path / "ckpt")
    norm = algorithm._normalization
    assert norm is not None

    venv = VecNormalize.load(
        str(tmp_path / "ckpt" / SB3_FILE), DummyVecEnv([lambda: Monitor(gym.make("Pendulum-v1"))])
    )
    assert (venv.training, venv.norm_obs, venv.norm_reward, venv.clip_obs) == (False, True, True, 5.0)
    assert (venv.gamma, venv.epsilon, venv.clip_reward) == (norm.gamma, norm.epsilon, norm.clip_reward)
    for theirs, ours in ((venv.obs_rms, norm.obs_rms), (venv.ret_rms, norm.ret_rms)):
        np.testing.assert_array_equal(theirs.mean, ours.mean)
        np.testing.assert_array_equal(theirs.var, ours.var)
        assert theirs.count == ours.count
    raw = rng.normal(50.0, 10.0, (5, 3)).astype(np.float32)
    np.testing.assert_array_equal(venv.normalize_obs(raw), norm.normalize_obs(raw))
    model = SAC.load(tmp_path / "ckpt" / "model.zip", env=venv, device="cpu")
    mean_return, _ = evaluate_policy(model, venv, n_eval_episodes=1)
    assert np.isfinite(mean_return)
