"""The numpy actor-critic loaded from an exported SB3 PPO/A2C policy reproduces SB3's inference."""

from __future__ import annotations

import contextlib
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import A2C, PPO, SAC
from stable_baselines3.common.distributions import StateDependentNoiseDistribution
from steady_learner.on_policy.export import actor_critic_bounds, export_actor_critic
from steady_shared.policies.actor_critic import ActorCriticPolicy, split_net_arch
from torch import nn

from tests.float32 import assert_f32_close

BATCH = 64

CASES: list[tuple[type[PPO] | type[A2C], dict[str, Any]]] = [
    (PPO, {"use_sde": False, "policy_kwargs": {"net_arch": [64, 64]}}),
    (PPO, {"use_sde": True, "policy_kwargs": {"net_arch": [64, 64]}}),
    (
        PPO,
        {
            "use_sde": True,
            "policy_kwargs": {"net_arch": {"pi": [32], "vf": [16, 16]}, "activation_fn": nn.ReLU},
        },
    ),
    (PPO, {"use_sde": True, "policy_kwargs": {"net_arch": [16], "use_expln": True, "full_std": False}}),
    (PPO, {"use_sde": True, "policy_kwargs": {"net_arch": [16, 16], "squash_output": True}}),
    (PPO, {"use_sde": True, "policy_kwargs": {"net_arch": {"pi": [], "vf": [8]}, "use_expln": True}}),
    (A2C, {"use_sde": True, "policy_kwargs": {"net_arch": {"pi": [16], "vf": [32]}}}),
    (A2C, {"use_sde": False, "policy_kwargs": {"net_arch": [], "activation_fn": nn.ReLU}}),
]
IDS = [f"{algo.__name__}-{i}" for i, (algo, _) in enumerate(CASES)]


def _build(algo: type[PPO] | type[A2C], kwargs: dict[str, Any], seed: int = 0) -> PPO | A2C:
    model = algo("MlpPolicy", gym.make("Pendulum-v1"), seed=seed, device="cpu", **kwargs)
    gen = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        # Spread log_std over both expln branches and shift the mean so clipping happens.
        log_std, action_net = model.policy.log_std, model.policy.action_net
        assert isinstance(log_std, torch.Tensor) and isinstance(action_net, nn.Linear)
        log_std.copy_(torch.randn(log_std.shape, generator=gen) * 0.7)
        action_net.bias.add_(torch.randn(action_net.bias.shape, generator=gen))
    return model


def _normal(dist: Any) -> torch.distributions.Normal:
    normal = dist.distribution
    assert isinstance(normal, torch.distributions.Normal)
    return normal


def _sde(policy: Any) -> StateDependentNoiseDistribution:
    assert isinstance(policy.action_dist, StateDependentNoiseDistribution)
    return policy.action_dist


def _entropy(ours: ActorCriticPolicy, obs: np.ndarray) -> np.ndarray:
    entropy = ours.entropy(obs)
    assert entropy is not None
    return entropy


def _numpy(model: PPO | A2C) -> ActorCriticPolicy:
    arrays, config = export_actor_critic(model)
    low, high = actor_critic_bounds(model)
    return ActorCriticPolicy.from_arrays(arrays, config, low, high)


def _obs(seed: int) -> np.ndarray:
    return (np.random.default_rng(seed).standard_normal((BATCH, 3)) * 3.0).astype(np.float32)


def _close(a: np.ndarray, b: np.ndarray) -> None:
    assert_f32_close(a, b)


@pytest.mark.parametrize(("algo", "kwargs"), CASES, ids=IDS)
def test_mean_value_log_prob_entropy_match_sb3(algo: type[PPO] | type[A2C], kwargs: dict[str, Any]) -> None:
    model = _build(algo, kwargs)
    policy = model.policy
    ours = _numpy(model)
    obs = _obs(1)
    obs_t = torch.as_tensor(obs)
    torch.manual_seed(3)
    with torch.no_grad():
        if policy.use_sde:
            policy.reset_noise(BATCH)  # one matrix per row: log_prob must not depend on it
        dist = policy.get_distribution(obs_t)
        mode = dist.get_actions(deterministic=True).numpy()
        sampled = dist.get_actions().numpy()
        values, log_prob, entropy = policy.evaluate_actions(obs_t, torch.as_tensor(sampled))
    _close(ours.mean_action(obs), mode)
    _close(ours.value(obs), values.numpy()[:, 0])
    _close(ours.log_prob(obs, sampled), log_prob.numpy())
    _close(ours.action_std(obs), _normal(dist).stddev.numpy())
    if entropy is None:
        assert ours.entropy(obs) is None
    else:
        _close(_entropy(ours, obs), entropy.numpy())
    deterministic, _ = policy.predict(obs, deterministic=True)
    _close(ours.predict_deterministic(obs), deterministic)
    # One observation answers with unbatched shapes and the same numbers.
    _close(ours.log_prob(obs[5], sampled[5]), log_prob.numpy()[5])
    _close(ours.value(obs[5]), values.numpy()[5, 0])


@pytest.mark.parametrize(
    ("algo", "kwargs"),
    [c for c in CASES if c[1]["use_sde"]],
    ids=[i for i, c in zip(IDS, CASES, strict=True) if c[1]["use_sde"]],
)
def test_gsde_action_for_a_known_matrix_matches_sb3(
    algo: type[PPO] | type[A2C], kwargs: dict[str, Any]
) -> None:
    model = _build(algo, kwargs)
    policy = model.policy
    ours = _numpy(model)
    obs = _obs(2)
    torch.manual_seed(4)
    policy.reset_noise(1)  # SB3's sample_weights: one exploration_mat used for the whole batch
    theta = _sde(policy).exploration_mat.detach().numpy()
    with torch.no_grad():
        sample = policy.get_distribution(torch.as_tensor(obs)).get_actions().numpy()
        _close(_sde(policy).get_std(policy.log_std).numpy(), ours.sigma)
    stored = ours.sde_action(obs, theta)
    _close(stored, sample)
    env_actions, _ = policy.predict(obs, deterministic=False)
    _close(ours.env_action(stored), env_actions)
    if ours.config.squash_output:
        assert np.abs(stored).max() <= 1.0
    else:
        assert (np.abs(stored) > 2.0).any(), "the test should exercise predict's clipping"
        assert not np.array_equal(ours.env_action(stored), stored)
    # The stored (unclipped) sample's log_prob is SB3's.
    with torch.no_grad():
        _, log_prob, _ = policy.evaluate_actions(torch.as_tensor(obs), torch.as_tensor(stored))
    _close(ours.log_prob(obs, stored), log_prob.numpy())


def test_a_squashed_policy_on_a_unit_action_space_matches_sb3() -> None:
    """On [-1, 1] the numpy rescale is the identity (SB3 computes (a + 1) - 1): within rounding."""
    env = gym.make("MountainCarContinuous-v0")  # a Box action space of [-1, 1]
    model = PPO("MlpPolicy", env, seed=3, device="cpu", use_sde=True, policy_kwargs={"squash_output": True})
    ours = _numpy(model)
    obs = (np.random.default_rng(3).standard_normal((BATCH, 2))).astype(np.float32)
    torch.manual_seed(5)
    model.policy.reset_noise(1)
    theta = _sde(model.policy).exploration_mat.detach().numpy()
    env_actions, _ = model.policy.predict(obs, deterministic=False)
    stored = ours.sde_action(obs, theta)
    np.testing.assert_array_equal(ours.env_action(stored), stored)  # nothing rescaled
    _close(stored, env_actions)
    _close(ours.env_action(ours.mean_action(obs)), model.policy.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize(("algo", "kwargs"), [c for c in CASES if not c[1]["use_sde"]])
def test_gaussian_action_from_given_eps_matches_sb3(
    algo: type[PPO] | type[A2C], kwargs: dict[str, Any]
) -> None:
    model = _build(algo, kwargs)
    ours = _numpy(model)
    obs = _obs(5)
    torch.manual_seed(6)
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.as_tensor(obs))
        sample = dist.get_actions().numpy()
        eps = ((torch.as_tensor(sample) - _normal(dist).mean) / _normal(dist).stddev).numpy()
    _close(ours.gaussian_action(obs, eps), sample)
    with pytest.raises(ValueError, match="use_sde=True"):
        ours.sde_action(obs, np.zeros((ours.latent_dim, 1), np.float32))


@pytest.mark.parametrize(
    "net_arch",
    [None, [8, 4], {"pi": [8]}, {"vf": [3, 2]}, {"pi": [5], "vf": [7]}, [{"pi": [6], "vf": [2]}], []],
)
def test_split_net_arch_matches_sb3_mlp_extractor(net_arch: Any) -> None:
    deprecated = isinstance(net_arch, list) and bool(net_arch) and isinstance(net_arch[0], dict)
    with pytest.warns(UserWarning) if deprecated else contextlib.nullcontext():
        model = PPO("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": net_arch}, device="cpu")
    _, config = export_actor_critic(model)
    assert split_net_arch(net_arch) == (config.pi_arch, config.vf_arch)


def test_bad_arrays_and_inputs_are_named() -> None:
    model = _build(PPO, CASES[2][1])
    arrays, config = export_actor_critic(model)
    low, high = actor_critic_bounds(model)
    bad = dict(arrays)
    bad["vf.1.weight"] = bad["vf.1.weight"][:, :3]
    with pytest.raises(ValueError, match=r"vf\.1\.weight has shape"):
        ActorCriticPolicy.from_arrays(bad, config, low, high)
    with pytest.raises(ValueError, match="missing actor-critic array"):
        ActorCriticPolicy.from_arrays({k: v for k, v in arrays.items() if k != "log_std"}, config, low, high)
    ours = ActorCriticPolicy.from_arrays(arrays, config, low, high)
    with pytest.raises(ValueError, match="observation has shape"):
        ours.value(np.zeros(4, np.float32))
    with pytest.raises(ValueError, match="actions has shape"):
        ours.log_prob(np.zeros((2, 3), np.float32), np.zeros((3, 1), np.float32))
    with pytest.raises(ValueError, match="exploration matrix has shape"):
        ours.sde_action(np.zeros(3, np.float32), np.zeros((3, 1), np.float32))
    with pytest.raises(ValueError, match="use_sde=False sample"):
        ours.gaussian_action(np.zeros(3, np.float32), np.zeros(1, np.float32))


def test_export_refuses_other_models() -> None:
    sac: Any = SAC("MlpPolicy", gym.make("Pendulum-v1"), device="cpu", buffer_size=10)
    with pytest.raises(ValueError, match="PPO or A2C"):
        export_actor_critic(sac)
    cartpole = PPO("MlpPolicy", gym.make("CartPole-v1"), device="cpu")
    with pytest.raises(ValueError, match="Box action space"):
        export_actor_critic(cartpole)


def test_tiny_gsde_variance_keeps_sb3_epsilon() -> None:
    """With sigma ~1e-3 the ``+ 1e-6`` inside SB3's std is a visible part of the log-probability."""
    model = _build(PPO, {"use_sde": True, "policy_kwargs": {"net_arch": [8]}})
    with torch.no_grad():
        model.policy.log_std.fill_(-7.0)
    ours = _numpy(model)
    obs = _obs(7)
    torch.manual_seed(8)
    model.policy.reset_noise(BATCH)  # draw from the tiny sigma, so samples lie near the mean
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.as_tensor(obs))
        sampled = dist.get_actions()
        _, log_prob, entropy = model.policy.evaluate_actions(torch.as_tensor(obs), sampled)
    assert entropy is not None
    _close(ours.action_std(obs), _normal(dist).stddev.numpy())
    _close(ours.log_prob(obs, sampled.numpy()), log_prob.numpy())
    _close(_entropy(ours, obs), entropy.numpy())
