"""PPO / A2C behind the learner seam, driven as `service.Learner` drives it (no Zenoh): rounds, versions,
stragglers, the budget, export with normalization, checkpoint and resume, rollback of a bad update."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import VecNormalize
from steady_learner.common.running_normalization import SB3_FILE
from steady_learner.on_policy.algorithm import OnPolicyAlgorithm
from steady_learner.settings import LearnerSettings
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.policies.actor_critic import ActorCriticConfig, ActorCriticPolicy
from steady_shared.policies.obs_normalization import split_normalization
from steady_shared.protocol.messages import BoxSpace, TransitionBatch
from steady_shared.zenoh.session import ZenohSettings

OBS = BoxSpace.of(np.full(3, -np.inf), np.full(3, np.inf))
ACT = BoxSpace.of(np.full(1, -2.0), np.full(1, 2.0))
STEPS = 8
TINY = {"net_arch": {"pi": [8], "vf": [8]}}


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def make(
    tmp_path: Path,
    *,
    algo: str = "ppo",
    n_envs: int = 2,
    n_timesteps: int = 1000,
    min_workers: int = 0,
    timeout: float = 30.0,
    clock: Clock | None = None,
    **extra: Any,
) -> tuple[OnPolicyAlgorithm, Counter[str]]:
    raw: dict[str, Any] = {
        "n_steps": STEPS,
        "n_envs": n_envs,
        "n_timesteps": n_timesteps,
        "use_sde": True,
        "policy_kwargs": TINY,
        **extra,
    }
    params: PPOParams | A2CParams
    if algo == "ppo":
        params = PPOParams.from_zoo({"batch_size": 8, "n_epochs": 2, **raw})
    else:
        params = A2CParams.from_zoo(raw)
    settings = LearnerSettings(
        run_id="run",
        run_dir=tmp_path,
        zenoh=ZenohSettings(),
        algorithm=algo,
        min_workers=min_workers,
        rollout_timeout_s=timeout,
    )
    algorithm = OnPolicyAlgorithm(settings, params, Exploration.parse("gsde"), clock=clock or Clock())
    counters: Counter[str] = Counter()
    algorithm.count = lambda name, amount: counters.update({name: amount})
    return algorithm, counters


def batch(
    actor: str, seq: int, version: int, n: int = STEPS, *, seed: int = 0, done_last: bool = False
) -> TransitionBatch:
    rng = np.random.default_rng(seed + 100 * seq)
    terminated = np.zeros(n, bool)
    terminated[-1] = done_last
    return TransitionBatch(
        run_id="run",
        actor_id=actor,
        seq=seq,
        policy_version=version,
        observations=rng.normal(size=(n, 3)).astype(np.float32) * 5,
        actions=rng.normal(size=(n, 1)).astype(np.float32) * 3,  # unclipped: beyond [-2, 2]
        rewards=rng.normal(size=n).astype(np.float32) * 10,
        next_observations=rng.normal(size=(n, 3)).astype(np.float32),
        terminated=terminated,
        truncated=np.zeros(n, bool),
        incarnation=1,
    )


def publish(algorithm: OnPolicyAlgorithm, version: int) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    arrays, config = algorithm.export()
    algorithm.on_published(version, 0.0)
    return arrays, config


def test_rounds_train_once_per_version_and_count_stale(tmp_path: Path) -> None:
    algorithm, counters = make(tmp_path)
    algorithm.build(OBS, ACT)
    assert algorithm.hello_fields() == {
        "learning_starts": 0,
        "use_sde_at_warmup": False,
        "sde_sample_freq": -1,
        "algorithm": "ppo",
        "rollout_steps": STEPS,
    }
    publish(algorithm, 0)
    before = [p.detach().clone() for p in algorithm.model.policy.parameters()]  # type: ignore[union-attr]
    assert algorithm.add(batch("w0", 0, 0), 0) == STEPS
    assert not algorithm.train(1.0) and not algorithm.publish_due(1.0)
    assert algorithm.add(batch("w1", 0, 0), 1) == STEPS
    assert algorithm.train(2.0)
    assert algorithm.num_timesteps == 2 * STEPS
    assert algorithm.publish_due(2.0) and not algorithm.train(3.0)  # one update per round
    metrics = algorithm.metrics()
    for name in (
        "train/approx_kl",
        "train/clip_fraction",
        "train/explained_variance",
        "train/std",
        "train/value_loss",
    ):
        assert np.isfinite(metrics[name]), name
    assert metrics["rollout/rounds"] == 1 and metrics["rollout/last_round_workers"] == 2
    after = list(algorithm.model.policy.parameters())  # type: ignore[union-attr]
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    assert algorithm.model.num_timesteps == 2 * STEPS  # type: ignore[union-attr]
    publish(algorithm, 1)
    assert algorithm.add(batch("w0", 1, 0), 2) == 0  # a late fragment of version 0
    assert counters["rollout/stale"] == STEPS
    assert not algorithm.train(4.0)


def test_export_loads_into_the_numpy_actor_critic(tmp_path: Path) -> None:
    algorithm, _ = make(tmp_path)
    algorithm.build(OBS, ACT)
    arrays, config = algorithm.export()
    assert split_normalization(arrays, config)[0] is None
    policy = ActorCriticPolicy.from_arrays(arrays, ActorCriticConfig.from_dict(config), ACT.low, ACT.high)
    obs = np.ones((2, 3), np.float32)
    with torch.no_grad():
        expected = algorithm.model.policy.predict_values(torch.as_tensor(obs)).numpy()[:, 0]  # type: ignore[union-attr]
    np.testing.assert_allclose(policy.value(obs), expected, atol=1e-5)


def test_stragglers_left_out_at_the_deadline_with_min_workers(tmp_path: Path) -> None:
    clock = Clock()
    algorithm, counters = make(tmp_path, n_envs=3, min_workers=1, timeout=5.0, clock=clock)
    algorithm.build(OBS, ACT)
    publish(algorithm, 0)
    clock.now = 10.0
    algorithm.add(batch("w2", 0, 0), 0)
    algorithm.add(batch("w0", 0, 0, n=3), 1)  # half a rollout: a straggler
    assert not algorithm.train(14.0)
    assert algorithm.train(15.0)
    assert algorithm.num_timesteps == STEPS  # K = 1 column
    assert algorithm.model.rollout_buffer.n_envs == 1  # type: ignore[union-attr]
    assert counters["rollout/stragglers"] == 2
    assert algorithm.metrics()["rollout/last_round_stragglers"] == 2
    assert algorithm.metrics()["rollout/last_round_s"] == 15.0  # published at 0, trained at 15


def test_partial_fragment_of_a_round_trained_at_the_deadline_is_counted(tmp_path: Path) -> None:
    clock = Clock()
    algorithm, counters = make(tmp_path, n_envs=2, min_workers=1, timeout=5.0, clock=clock)
    algorithm.build(OBS, ACT)
    publish(algorithm, 0)
    algorithm.add(batch("w0", 0, 0), 0)
    algorithm.add(batch("w1", 0, 0, n=3), 1)  # w1 is 3 transitions into its rollout
    assert algorithm.metrics()["rollout/held_transitions"] == STEPS + 3
    assert algorithm.train(5.0)  # the deadline: trained on w0 alone
    assert algorithm.num_timesteps == STEPS
    assert counters["rollout/dropped_transitions"] == 3 and counters["worker/w1/dropped"] == 3
    assert counters["worker/w0/dropped"] == 0 and algorithm.metrics()["rollout/held_transitions"] == 0
    publish(algorithm, 1)
    algorithm.add(batch("w1", 1, 0, n=STEPS - 3), 2)  # the rest of w1's rollout of v0 arrives late
    assert counters["rollout/stale"] == STEPS - 3
    # every transition received is trained on, stale or dropped
    assert algorithm.num_timesteps + counters["rollout/stale"] + counters["rollout/dropped_transitions"] == (
        2 * STEPS
    )


def test_transitions_held_at_a_checkpoint_are_counted_dropped_after_a_restart(tmp_path: Path) -> None:
    algorithm, _ = make(tmp_path)
    algorithm.build(OBS, ACT)
    publish(algorithm, 0)
    algorithm.add(batch("w0", 0, 0), 0)
    algorithm.add(batch("w1", 0, 0, n=3), 1)
    state = algorithm.save(tmp_path / "ckpt")
    assert state["held_transitions"] == {"w0": STEPS, "w1": 3}

    again, counters = make(tmp_path)
    again.restore(tmp_path / "ckpt", OBS, ACT, state, algorithm.num_timesteps)
    assert counters["rollout/dropped_transitions"] == STEPS + 3
    assert counters["worker/w0/dropped"] == STEPS and counters["worker/w1/dropped"] == 3


def test_budget_ends_after_the_round_that_reaches_it(tmp_path: Path) -> None:
    algorithm, counters = make(tmp_path, n_timesteps=20)
    algorithm.build(OBS, ACT)
    for version in range(2):
        publish(algorithm, version)
        assert not algorithm.budget_reached()
        algorithm.add(batch("w0", version, version), version)
        algorithm.add(batch("w1", version, version), version)
        assert algorithm.train(float(version))
    assert algorithm.budget_reached() and algorithm.num_timesteps == 32 and not algorithm.work_left()
    publish(algorithm, 2)
    assert algorithm.add(batch("w0", 2, 2), 2) == 0
    algorithm.add(batch("w1", 2, 2), 2)
    assert not algorithm.train(5.0)
    assert algorithm.num_timesteps == 32
    assert counters["transport/after_budget"] == 2 * STEPS and counters["rollout/stale"] == 0


def test_linear_schedule_follows_the_budget(tmp_path: Path) -> None:
    algorithm, _ = make(tmp_path, n_timesteps=64, learning_rate="lin_0.001")
    algorithm.build(OBS, ACT)
    publish(algorithm, 0)
    algorithm.add(batch("w0", 0, 0), 0)
    algorithm.add(batch("w1", 0, 0), 0)
    algorithm.train(0.0)
    lr = algorithm.model.policy.optimizer.param_groups[0]["lr"]  # type: ignore[union-attr]
    assert lr == pytest.approx(0.001 * (1 - 16 / 64))


def test_a2c_trains_a_round(tmp_path: Path) -> None:
    algorithm, _ = make(tmp_path, algo="a2c")
    algorithm.build(OBS, ACT)
    assert algorithm.name == "a2c" and algorithm.hello_fields()["algorithm"] == "a2c"
    publish(algorithm, 0)
    algorithm.add(batch("w0", 0, 0), 0)
    algorithm.add(batch("w1", 0, 0), 0)
    assert algorithm.train(0.0)
    assert np.isfinite(algorithm.metrics()["train/policy_loss"])


def test_normalize_ships_frozen_stats_and_updates_them_per_round(tmp_path: Path) -> None:
    algorithm, _ = make(tmp_path, normalize=True)
    algorithm.build(OBS, ACT)
    arrays, config = publish(algorithm, 0)
    first, _, _ = split_normalization(arrays, config, obs_dim=3)
    assert first is not None and (first.mean == 0).all() and (first.var == 1).all()
    b0, b1 = batch("w0", 0, 0), batch("w1", 0, 0, seed=1)
    algorithm.add(b0, 0)
    algorithm.add(b1, 0)
    algorithm.train(0.0)
    stored = algorithm.model.rollout_buffer.observations  # type: ignore[union-attr]
    # train() flattened the buffer worker-major: worker 0's steps first; normalized with v0's stats
    np.testing.assert_allclose(stored[:STEPS], first(b0.observations), atol=1e-6)
    np.testing.assert_allclose(stored[STEPS:], first(b1.observations), atol=1e-6)
    arrays, config = publish(algorithm, 1)
    second, _, _ = split_normalization(arrays, config, obs_dim=3)
    assert second is not None
    both = np.concatenate([b0.observations, b1.observations])
    np.testing.assert_allclose(second.mean, both.mean(axis=0), rtol=1e-4)
    assert np.abs(algorithm.model.rollout_buffer.rewards).max() <= 10.0  # type: ignore[union-attr]


def test_checkpoint_resumes_model_normalization_and_episode_flags(tmp_path: Path) -> None:
    algorithm, _ = make(tmp_path, normalize=True)
    algorithm.build(OBS, ACT)
    publish(algorithm, 0)
    algorithm.add(batch("w0", 0, 0, done_last=True), 0)
    algorithm.add(batch("w1", 0, 0), 0)
    algorithm.train(0.0)
    arrays, config = publish(algorithm, 1)
    state = algorithm.save(tmp_path / "ckpt")
    assert state["episode_flags"] == {"w0": [1, 1], "w1": [1, 0]}
    # SB3's own VecNormalize with the run's statistics, for RL Zoo's enjoy and VecNormalize.load
    assert algorithm.model is not None and algorithm._normalization is not None
    vec = VecNormalize.load(str(tmp_path / "ckpt" / SB3_FILE), algorithm.model.get_env())
    np.testing.assert_array_equal(vec.obs_rms.mean, algorithm._normalization.obs_rms.mean)
    np.testing.assert_array_equal(vec.ret_rms.var, algorithm._normalization.ret_rms.var)

    again, _ = make(tmp_path, normalize=True)
    assert again.saved_spaces(tmp_path / "ckpt") == (OBS, ACT)
    again.restore(tmp_path / "ckpt", OBS, ACT, state, algorithm.num_timesteps)
    assert again.num_timesteps == 2 * STEPS and again.model.num_timesteps == 2 * STEPS  # type: ignore[union-attr]
    arrays2, config2 = publish(again, 2)
    assert config2 == config and arrays2.keys() == arrays.keys()
    for name in arrays:
        np.testing.assert_array_equal(arrays2[name], arrays[name], err_msg=name)
    again.add(batch("w0", 1, 2), 0)
    again.add(batch("w1", 1, 2), 0)
    assert again.train(0.0)
    starts = again.model.rollout_buffer.episode_starts[0]  # type: ignore[union-attr]
    assert starts.tolist() == [1.0, 0.0]  # w0's last transition before the restart was terminal


def test_non_finite_update_is_rolled_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    algorithm, _ = make(tmp_path)
    algorithm.build(OBS, ACT)
    model = algorithm.model
    assert model is not None
    publish(algorithm, 0)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}

    def poisoned_train() -> None:
        with torch.no_grad():
            next(model.policy.parameters()).fill_(float("nan"))
        model.logger.record("train/loss", float("nan"))

    monkeypatch.setattr(model, "train", poisoned_train)
    algorithm.add(batch("w0", 0, 0), 0)
    algorithm.add(batch("w1", 0, 0), 0)
    assert algorithm.train(0.0)  # the round is consumed, its update thrown away
    for name, value in model.policy.state_dict().items():
        assert torch.equal(value, before[name]), name
    assert algorithm.metrics()["learner/rollbacks"] == 1
    assert algorithm.publish_due(0.0)


def test_settings_that_cannot_apply_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="min_workers"):
        make(tmp_path, n_envs=2, min_workers=3)
