"""Every exploration strategy's learner-side policy, exported, must act like SB3's actor in numpy.

gSDE's parity is covered in depth by tests/shared/policies/test_policy.py; here: the unstructured squashed
Gaussian (`use_sde=False`) and the observation-input SDE policy, built by the learner's `build_sac`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC
from steady_learner.sac.export import action_bounds, export_actor
from steady_learner.sac.model import build_sac
from steady_learner.sac.sde_obs import ObsSDEActor
from steady_shared.exploration.strategies import STRATEGIES, Exploration
from steady_shared.params.sac import SACParams
from steady_shared.policies.sac_actor import SACActorPolicy
from steady_shared.protocol.messages import BoxSpace

from tests.float32 import assert_f32_close

OBS = BoxSpace.of(np.full(5, -np.inf), np.full(5, np.inf))
ACT = BoxSpace.of(np.array([-1.0, -2.0, 0.0]), np.array([1.0, 2.0, 3.0]))


def model_for(strategy: str, arch: list[int], seed: int = 3) -> SAC:
    params = SACParams(
        buffer_size=10, learning_starts=0, policy_kwargs={"net_arch": arch, "log_std_init": -1.0}
    )
    model = build_sac(
        params, Exploration.parse(strategy), OBS, ACT, seed=seed, tensorboard_log=None, device="cpu"
    )
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():  # move the fresh weights off their init so every term matters
        for p in model.actor.parameters():
            p.add_(torch.randn(p.shape, generator=gen) * 0.3)
    return model


def numpy_policy(model: SAC) -> SACActorPolicy:
    arrays, config = export_actor(model)
    low, high = action_bounds(model)
    return SACActorPolicy.from_arrays(arrays, config, low, high)


def observations(seed: int) -> np.ndarray:
    return (np.random.default_rng(seed).standard_normal((16, 5)) * 2.0).astype(np.float32)


@pytest.mark.parametrize("arch", [[8], [16, 16], []])
def test_unstructured_gaussian_matches_sb3(arch: list[int]) -> None:
    model = model_for("gaussian", arch)
    assert not model.use_sde and type(model.actor.log_std) is torch.nn.Linear
    policy = numpy_policy(model)
    assert policy.distribution == "squashed_gaussian"
    obs = observations(1)
    obs_t = torch.as_tensor(obs)
    with torch.no_grad():
        mean_t, log_std_t, _ = model.actor.get_action_dist_params(obs_t)
    mu, std = policy.mean_std(obs)
    assert_f32_close(mu, mean_t.numpy())
    assert_f32_close(std, log_std_t.exp().numpy())
    expected, _ = model.predict(obs, deterministic=True)
    assert_f32_close(policy.act(obs), expected)

    # sampled actions: SB3 samples mean + std * eps with torch's generator; replay the same draw
    torch.manual_seed(11)
    with torch.no_grad():
        squashed = model.actor(obs_t, deterministic=False).numpy()
    torch.manual_seed(11)
    with torch.no_grad():
        draw = torch.distributions.Normal(mean_t, log_std_t.exp()).rsample()
    eps = ((draw - mean_t) / log_std_t.exp()).numpy()
    sb3_actions = model.policy.unscale_action(squashed)
    assert_f32_close(policy.gaussian_action(obs, eps), sb3_actions)
    for o, e, a in zip(obs[:4], eps[:4], sb3_actions[:4], strict=True):
        assert_f32_close(policy.gaussian_action(o, e), a)


def test_unstructured_std_is_clamped_like_sb3() -> None:
    model = model_for("gaussian", [8])
    with torch.no_grad():
        model.actor.log_std.bias[0] = 50.0
        model.actor.log_std.bias[1] = -80.0
    policy = numpy_policy(model)
    _, std = policy.mean_std(observations(2))
    assert np.allclose(std[:, 0], np.exp(2.0)) and np.allclose(std[:, 1], np.exp(-20.0))


@pytest.mark.parametrize("arch", [[8], [16, 16]])
def test_observation_input_sde_matches_sb3(arch: list[int]) -> None:
    model = model_for("sde_obs", arch)
    assert type(model.actor) is ObsSDEActor and model.actor.log_std.shape == (5, 3)
    policy = numpy_policy(model)
    assert policy.distribution == "sde_obs" and policy.noise_dim == 5
    np.testing.assert_allclose(policy.sigma, model.actor.get_std().detach().numpy(), rtol=1e-6)
    obs = observations(4)
    noise = policy.new_noise(seed=5)
    for _ in range(2):
        theta = noise.resample()
        model.actor.reset_noise()
        model.actor.action_dist.exploration_mat = torch.tensor(theta)
        model.actor.action_dist.exploration_matrices = torch.tensor(theta)[None]
        expected, _ = model.predict(obs, deterministic=False)
        assert_f32_close(policy.act(obs, theta), expected)
        assert_f32_close(policy.act(obs[0], theta), expected[0])
    expected, _ = model.predict(obs, deterministic=True)
    assert_f32_close(policy.act(obs), expected)


def test_observation_input_sde_survives_save_and_load(tmp_path: Path) -> None:
    model = model_for("sde_obs", [8])
    model.save(tmp_path / "m.zip")
    loaded = SAC.load(tmp_path / "m.zip", device="cpu")
    assert type(loaded.actor) is ObsSDEActor
    obs = observations(6)
    np.testing.assert_allclose(numpy_policy(loaded).act(obs), numpy_policy(model).act(obs), atol=0)


@pytest.mark.parametrize("strategy", sorted(STRATEGIES))
def test_every_strategy_builds_the_policy_it_needs(strategy: str) -> None:
    model = model_for(strategy, [8])
    exploration = Exploration.parse(strategy)
    assert model.use_sde == exploration.use_sde
    assert numpy_policy(model).distribution == exploration.distribution
