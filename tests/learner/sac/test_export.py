"""Exporting an SB3 SAC actor and loading it into the numpy policy reproduces SB3's actions."""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from steady_learner.common.torch_export import activation_name
from steady_learner.sac.export import action_bounds, export_actor
from steady_shared.policies.sac_actor import PolicyConfig, SACActorPolicy
from torch import nn

from tests.float32 import assert_f32_close


class BoxEnv(gym.Env[np.ndarray, np.ndarray]):
    """Minimal env with configurable observation space and 4-D actions on non-symmetric bounds."""

    def __init__(self, obs_shape: tuple[int, ...] = (5,)) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=obs_shape, dtype=np.float32)
        self.action_space = spaces.Box(
            np.array([-2.0, 0.0, -1.0, 10.0], np.float32), np.array([1.0, 3.0, 1.0, 12.0], np.float32)
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.zeros(self.observation_space.shape, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros(self.observation_space.shape, dtype=np.float32), 0.0, False, False, {}


def make_sac(env: gym.Env | None = None, **policy_kwargs: Any) -> SAC:
    kwargs: dict[str, Any] = dict(net_arch=[16, 16], log_std_init=-0.5)
    kwargs.update(policy_kwargs)
    use_sde = kwargs.pop("use_sde", True)
    return SAC(
        "MlpPolicy",
        env if env is not None else BoxEnv(),
        use_sde=use_sde,
        buffer_size=1,
        learning_starts=0,
        device="cpu",
        seed=0,
        policy_kwargs=kwargs,
    )


@pytest.mark.parametrize(("activation", "name"), [(nn.Tanh, "tanh"), (nn.ELU, "elu")])
@pytest.mark.parametrize("use_expln", [False, True])
def test_export_round_trip_matches_sb3(activation: type[nn.Module], name: str, use_expln: bool) -> None:
    model = make_sac(activation_fn=activation, use_expln=use_expln, clip_mean=1.5)
    with torch.no_grad():
        model.actor.log_std.add_(
            torch.randn(model.actor.log_std.shape, generator=torch.Generator().manual_seed(1))
        )
    arrays, config = export_actor(model)
    assert config == PolicyConfig(
        activation=name, clip_mean=1.5, use_expln=use_expln, full_std=True, net_arch=[16, 16]
    )
    assert set(arrays) == {
        "latent.0.weight",
        "latent.0.bias",
        "latent.1.weight",
        "latent.1.bias",
        "mu.weight",
        "mu.bias",
        "log_std",
    }
    assert all(a.dtype == np.float32 for a in arrays.values())
    low, high = action_bounds(model)
    policy = SACActorPolicy.from_arrays(arrays, PolicyConfig.from_dict(config.to_dict()), low, high)

    np.testing.assert_allclose(policy.sigma, model.actor.get_std().detach().numpy(), rtol=1e-6)
    obs = np.random.default_rng(0).standard_normal((10, 5)).astype(np.float32) * 2
    assert_f32_close(policy.act(obs), model.predict(obs, deterministic=True)[0])
    theta = policy.new_noise(9).resample()
    model.actor.reset_noise()
    model.actor.action_dist.exploration_mat = torch.tensor(theta)
    expected = model.predict(obs, deterministic=False)[0]
    assert_f32_close(policy.act(obs, theta), expected)
    for o, e in zip(obs[:3], expected[:3], strict=True):
        assert_f32_close(policy.act(o, theta), e)


def test_exported_arrays_are_independent_copies() -> None:
    model = make_sac()
    arrays, _ = export_actor(model)
    before = arrays["mu.weight"].copy()
    with torch.no_grad():
        model.actor.mu[0].weight.add_(1.0)
        model.actor.log_std.add_(1.0)
    np.testing.assert_array_equal(arrays["mu.weight"], before)
    arrays["log_std"][:] = 5.0  # writing the copy leaves the model alone
    assert float(model.actor.log_std.detach().max()) < 5.0


def test_export_without_clip_mean() -> None:
    model = make_sac(clip_mean=0.0)
    assert isinstance(model.actor.mu, nn.Linear)
    arrays, config = export_actor(model)
    assert config.clip_mean == 0.0
    policy = SACActorPolicy.from_arrays(arrays, config, *action_bounds(model))
    obs = np.random.default_rng(1).standard_normal((4, 5)).astype(np.float32)
    assert_f32_close(policy.act(obs), model.predict(obs, deterministic=True)[0])


def test_action_bounds() -> None:
    model = make_sac()
    low, high = action_bounds(model)
    assert low.dtype == high.dtype == np.float32
    np.testing.assert_array_equal(low, [-2.0, 0.0, -1.0, 10.0])
    np.testing.assert_array_equal(high, [1.0, 3.0, 1.0, 12.0])
    low[0] = 99.0
    assert model.action_space.low[0] == -2.0


def test_use_sde_false_exports_the_unstructured_actor() -> None:
    arrays, config = export_actor(make_sac(use_sde=False))
    assert config.distribution == "squashed_gaussian" and config.clip_mean == 0.0
    assert "log_std" not in arrays and {"log_std.weight", "log_std.bias"} <= set(arrays)


def test_rejects_unsupported_activation() -> None:
    with pytest.raises(ValueError, match="Softplus is not supported"):
        export_actor(make_sac(activation_fn=nn.Softplus))
    with pytest.raises(ValueError, match=r"LeakyReLU with negative_slope=0\.2"):
        export_actor(make_sac(activation_fn=functools.partial(nn.LeakyReLU, negative_slope=0.2)))
    with pytest.raises(ValueError, match=r"ELU with alpha=0\.5"):
        export_actor(make_sac(activation_fn=functools.partial(nn.ELU, alpha=0.5)))
    with pytest.raises(ValueError, match="approximate='tanh'"):
        export_actor(make_sac(activation_fn=functools.partial(nn.GELU, approximate="tanh")))


def test_activation_names() -> None:
    expected = {
        nn.ReLU(): "relu",
        nn.Tanh(): "tanh",
        nn.ELU(): "elu",
        nn.LeakyReLU(): "leaky_relu",
        nn.SiLU(): "silu",
        nn.GELU(): "gelu",
    }
    for module, name in expected.items():
        assert activation_name(module) == name


def test_rejects_multi_dimensional_and_image_observations() -> None:
    with pytest.raises(ValueError, match="1-D Box observation space"):
        export_actor(make_sac(env=BoxEnv(obs_shape=(2, 3))))

    class ImageEnv(BoxEnv):
        def __init__(self) -> None:
            super().__init__()
            self.observation_space = spaces.Box(0, 255, shape=(3, 16, 16), dtype=np.uint8)

    with pytest.raises(ValueError, match="1-D Box observation space"):
        export_actor(make_sac(env=ImageEnv(), net_arch=[8]))


def test_rejects_custom_features_extractor() -> None:
    class Doubler(BaseFeaturesExtractor):
        def __init__(self, observation_space: spaces.Box) -> None:
            super().__init__(observation_space, features_dim=5)

        def forward(self, observations: torch.Tensor) -> torch.Tensor:
            return observations * 2

    with pytest.raises(ValueError, match="FlattenExtractor, got Doubler"):
        export_actor(make_sac(features_extractor_class=Doubler))


def test_rejects_non_sac() -> None:
    with pytest.raises(ValueError, match="SAC model"):
        export_actor(object())  # type: ignore[arg-type]
