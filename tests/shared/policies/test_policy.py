"""The numpy SAC actor must reproduce stable-baselines3's SAC actor (gSDE) on env-unit actions."""

from __future__ import annotations

import itertools
import json
import re
import subprocess
import sys
import zlib
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.sac.policies import Actor
from steady_shared.exploration.gsde import GSDENoise
from steady_shared.policies.sac_actor import SUPPORTED_ACTIVATIONS, PolicyConfig, SACActorPolicy
from torch import nn

from tests.float32 import assert_f32_close

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "elu": nn.ELU,
    "leaky_relu": nn.LeakyReLU,
    "silu": nn.SiLU,
    "gelu": nn.GELU,
}
ARCHS = [[8], [16, 16], [32, 16, 8]]
FLAGS = list(itertools.product([False, True], [False, True], [2.0, 0.0]))  # use_expln, full_std, clip_mean


class BoxEnv(gym.Env[np.ndarray, np.ndarray]):
    """Minimal env with a 7-D observation and 5-D actions on non-symmetric bounds (or on [-1, 1],
    where the numpy policy skips the rescale)."""

    def __init__(self, unit: bool = False) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(7,), dtype=np.float32)
        low = np.array([-2.0, 0.0, -1.0, 0.5, -10.0], dtype=np.float32)
        high = np.array([1.0, 3.0, 1.0, 0.75, 5.0], dtype=np.float32)
        if unit:
            low, high = np.full(5, -1.0, dtype=np.float32), np.ones(5, dtype=np.float32)
        self.action_space = spaces.Box(low, high, dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.zeros(7, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros(7, dtype=np.float32), 0.0, False, False, {}


def make_env(name: str) -> gym.Env:
    return gym.make("Pendulum-v1") if name == "pendulum" else BoxEnv(unit=name == "unit")


def make_model(
    env: gym.Env,
    arch: list[int],
    activation: str,
    use_expln: bool,
    full_std: bool,
    clip_mean: float,
    seed: int,
) -> SAC:
    """A gSDE SAC whose log_std and mean layer are perturbed so every branch is exercised."""
    torch.manual_seed(seed)
    model = SAC(
        "MlpPolicy",
        env,
        use_sde=True,
        buffer_size=1,
        learning_starts=0,
        device="cpu",
        seed=seed,
        policy_kwargs=dict(
            net_arch=arch,
            activation_fn=ACTIVATIONS[activation],
            use_expln=use_expln,
            clip_mean=clip_mean,
            log_std_init=-1.0,
        ),
    )
    if not full_std:
        # SACPolicy never forwards full_std to its Actor (always True): rebuild the actor with a
        # shared std, as a learner that customises its policy would.
        kwargs = model.policy._update_features_extractor(model.policy.actor_kwargs, None)
        model.policy.actor = Actor(**kwargs, full_std=False)
        model.actor = model.policy.actor
    gen = torch.Generator().manual_seed(seed)
    actor = model.actor
    with torch.no_grad():
        actor.log_std += torch.randn(actor.log_std.shape, generator=gen) * 0.5
        actor.log_std.view(-1)[0] = 0.7  # positive: the expln log1p branch
        actor.log_std.view(-1)[-1] = -0.4
        mu_linear = actor.mu[0] if isinstance(actor.mu, nn.Sequential) else actor.mu
        mu_linear.weight *= 4.0
        mu_linear.bias += torch.randn(mu_linear.bias.shape, generator=gen) * 0.5
        mu_linear.bias[0] = 2.6  # |mu| past clip_mean for many observations: the Hardtanh matters
        mu_linear.bias[-1] = -2.6
    return model


def sb3_arrays(model: SAC) -> dict[str, np.ndarray]:
    """Arrays in the numpy policy's naming, read straight from the SB3 actor's modules."""
    actor = model.actor
    out: dict[str, np.ndarray] = {}
    linears = [m for m in actor.latent_pi if isinstance(m, nn.Linear)]
    for i, lin in enumerate(linears):
        out[f"latent.{i}.weight"] = lin.weight.detach().numpy().copy()
        out[f"latent.{i}.bias"] = lin.bias.detach().numpy().copy()
    mu_linear = actor.mu[0] if isinstance(actor.mu, nn.Sequential) else actor.mu
    out["mu.weight"] = mu_linear.weight.detach().numpy().copy()
    out["mu.bias"] = mu_linear.bias.detach().numpy().copy()
    out["log_std"] = actor.log_std.detach().numpy().copy()
    return out


def numpy_policy(
    model: SAC, arch: list[int], activation: str, use_expln: bool, full_std: bool, clip_mean: float
):
    config = PolicyConfig(
        activation=activation, clip_mean=clip_mean, use_expln=use_expln, full_std=full_std, net_arch=arch
    )
    space = model.action_space
    return SACActorPolicy.from_arrays(sb3_arrays(model), config, space.low, space.high)


def set_exploration_matrix(model: SAC, theta: np.ndarray) -> None:
    actor = model.actor
    actor.reset_noise()  # make sure the distribution's matrices exist, then overwrite them
    actor.action_dist.exploration_mat = torch.tensor(theta)
    actor.action_dist.exploration_matrices = torch.tensor(theta)[None]


CASES = (
    [
        pytest.param(
            "box",
            arch,
            act,
            *flags,
            id=f"box-{'x'.join(map(str, arch))}-{act}-e{flags[0]:d}f{flags[1]:d}c{flags[2]:g}",
        )
        for arch in ARCHS
        for act in ACTIVATIONS
        for flags in FLAGS
    ]
    + [
        pytest.param("pendulum", ARCHS[i % 3], act, *FLAGS[(i * 3) % 8], id=f"pendulum-{act}-{i}")
        for i, act in enumerate(list(ACTIVATIONS) * 2)
    ]
    + [
        pytest.param("unit", ARCHS[i % 3], act, *FLAGS[(i * 5) % 8], id=f"unit-{act}-{i}")
        for i, act in enumerate(ACTIVATIONS)
    ]
)


@pytest.mark.parametrize(("env_name", "arch", "activation", "use_expln", "full_std", "clip_mean"), CASES)
def test_matches_sb3(
    env_name: str, arch: list[int], activation: str, use_expln: bool, full_std: bool, clip_mean: float
) -> None:
    seed = zlib.crc32(repr((env_name, arch, activation, use_expln, full_std, clip_mean)).encode()) % 10_000
    env = make_env(env_name)
    model = make_model(env, arch, activation, use_expln, full_std, clip_mean, seed)
    policy = numpy_policy(model, arch, activation, use_expln, full_std, clip_mean)
    obs_dim = env.observation_space.shape[0]
    rng = np.random.default_rng(seed)
    obs = (rng.standard_normal((12, obs_dim)) * 2.0).astype(np.float32)
    actor = model.actor

    # (c) sigma: numpy sde_std vs SB3's get_std
    np.testing.assert_allclose(policy.sigma, actor.get_std().detach().numpy(), rtol=1e-6, atol=0)

    # latent and mean vs the torch modules
    with torch.no_grad():
        t_latent = actor.latent_pi(torch.as_tensor(obs))
        t_mu = actor.mu(t_latent).numpy()
    latent = policy.latent(obs)
    assert_f32_close(latent, t_latent.numpy())
    assert_f32_close(policy.latent(obs[0]), t_latent.numpy()[0])
    mu = policy.mean_actions(latent)
    assert_f32_close(mu, t_mu)
    if clip_mean > 0:
        assert np.abs(mu).max() <= clip_mean
        assert np.isclose(np.abs(mu), clip_mean).any(), "the Hardtanh clip was never exercised"
    else:
        assert np.abs(mu).max() > 2.0, "without clip the mean should exceed SB3's default bound here"

    # (a) deterministic actions, batch and one by one
    expected, _ = model.predict(obs, deterministic=True)
    assert_f32_close(policy.deterministic_action(obs), expected)
    for o, e in zip(obs, expected, strict=True):
        single = policy.act(o)
        assert single.shape == (policy.action_dim,) and single.dtype == np.float32
        assert_f32_close(single, e)

    # (b) noisy actions with the same exploration matrix, drawn by the numpy gSDE code
    noise = policy.new_noise(seed)
    for _ in range(2):
        theta = noise.resample()
        set_exploration_matrix(model, theta)
        expected, _ = model.predict(obs, deterministic=False)
        assert_f32_close(policy.noisy_action(obs, theta), expected)
        for o in obs[:4]:
            e, _ = model.predict(o, deterministic=False)
            assert_f32_close(policy.act(o, theta), e)
        det = policy.act(obs)
        assert not np.allclose(policy.act(obs, theta), det, atol=1e-3), "noise had no effect"


def test_a_unit_action_space_gives_the_squashed_mean_itself() -> None:
    """On [-1, 1] the rescale is the identity: the action is tanh(mu) to the bit (SB3's (a + 1) - 1
    is within one rounding of it, which test_matches_sb3's unit cases check)."""
    model = make_model(BoxEnv(unit=True), [16, 16], "relu", False, True, 2.0, 5)
    policy = numpy_policy(model, [16, 16], "relu", False, True, 2.0)
    obs = np.random.default_rng(5).standard_normal((9, 7)).astype(np.float32)
    squashed = np.tanh(policy.mean_actions(policy.latent(obs)))
    np.testing.assert_array_equal(policy.deterministic_action(obs), squashed)
    one = np.float32(1)
    assert ((squashed + one) - one != squashed).any(), "SB3's order would round none of these"


def test_empty_net_arch_uses_observation_as_latent() -> None:
    model = make_model(BoxEnv(), [], "relu", True, False, 2.0, 3)
    policy = numpy_policy(model, [], "relu", True, False, 2.0)
    assert policy.latent_dim == policy.obs_dim == 7
    obs = np.random.default_rng(0).standard_normal((5, 7)).astype(np.float32)
    theta = policy.new_noise(1).resample()
    set_exploration_matrix(model, theta)
    assert_f32_close(policy.act(obs, theta), model.predict(obs, deterministic=False)[0])
    assert_f32_close(policy.act(obs[1], theta), model.predict(obs[1], deterministic=False)[0])
    assert_f32_close(policy.act(obs), model.predict(obs, deterministic=True)[0])


# ---------------------------------------------------------------------------- hot-path behaviour


def small_policy(activation: str = "tanh", full_std: bool = True) -> SACActorPolicy:
    rng = np.random.default_rng(0)
    arrays = {
        "latent.0.weight": rng.standard_normal((6, 3)).astype(np.float32),
        "latent.0.bias": rng.standard_normal(6).astype(np.float32),
        "latent.1.weight": rng.standard_normal((4, 6)).astype(np.float32),
        "latent.1.bias": rng.standard_normal(4).astype(np.float32),
        "mu.weight": rng.standard_normal((2, 4)).astype(np.float32),
        "mu.bias": rng.standard_normal(2).astype(np.float32),
        "log_std": np.full((4, 2 if full_std else 1), -1.0, dtype=np.float32),
    }
    config = PolicyConfig(
        activation=activation, clip_mean=2.0, use_expln=False, full_std=full_std, net_arch=[6, 4]
    )
    return SACActorPolicy.from_arrays(
        arrays, config, np.array([-1.0, 0.0], np.float32), np.array([1.0, 10.0], np.float32)
    )


def test_act_returns_fresh_arrays_and_leaves_inputs_alone() -> None:
    policy = small_policy()
    theta = policy.new_noise(0).resample()  # read-only matrix
    obs_a = np.array([0.1, -0.2, 0.3], dtype=np.float32)
    obs_b = np.array([1.0, 2.0, -3.0], dtype=np.float32)
    obs_a_copy, theta_copy = obs_a.copy(), theta.copy()
    first = policy.act(obs_a, theta)
    kept = first.copy()
    second = policy.act(obs_b, theta)
    np.testing.assert_array_equal(first, kept)  # not overwritten by the reused buffers
    assert not np.shares_memory(first, second)
    np.testing.assert_array_equal(obs_a, obs_a_copy)
    np.testing.assert_array_equal(theta, theta_copy)
    np.testing.assert_array_equal(policy.act(obs_a, theta), first)
    # float64 observations are cast like SB3's obs_to_tensor does
    np.testing.assert_array_equal(policy.act(obs_a.astype(np.float64), theta), first)
    assert np.all(first >= policy.action_low) and np.all(first <= policy.action_high)


def test_act_rejects_bad_inputs() -> None:
    policy = small_policy()
    with pytest.raises(ValueError, match="observation has shape"):
        policy.act(np.zeros(4, np.float32))
    with pytest.raises(ValueError, match="observation has shape"):
        policy.act(np.zeros((2, 2, 3), np.float32))
    with pytest.raises(ValueError, match="observation contains NaN"):
        policy.act(np.array([0.0, np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match="exploration matrix has shape"):
        policy.act(np.zeros(3, np.float32), np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError, match="non-finite action"):
        policy.act(np.ones(3, np.float32), np.full((4, 2), np.nan, np.float32))
    with pytest.raises(ValueError, match="latent has shape"):
        policy.mean_actions(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match="needs an exploration matrix"):
        policy.noisy_action(np.zeros(3, np.float32), None)  # type: ignore[arg-type]


def test_properties() -> None:
    policy = small_policy(full_std=False)
    assert (policy.obs_dim, policy.latent_dim, policy.action_dim) == (3, 4, 2)
    assert policy.log_std.shape == (4, 1)
    assert policy.sigma.shape == (4, 2)
    np.testing.assert_allclose(policy.sigma, np.exp(-1.0), rtol=1e-6)
    assert isinstance(policy.new_noise(3), GSDENoise)
    with pytest.raises(ValueError):
        policy.log_std[0, 0] = 1.0  # read-only view of the loaded parameter


@pytest.mark.process
def test_policy_modules_do_not_import_torch() -> None:
    code = (
        "import sys\n"
        "import steady_shared.policies.sac_actor, steady_shared.exploration.gsde, steady_shared.continuity\n"
        "bad = sorted(m for m in ('torch', 'stable_baselines3', 'gymnasium') if m in sys.modules)\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == ""


# ---------------------------------------------------------------------------- from_arrays validation


def valid_inputs() -> tuple[dict[str, np.ndarray], PolicyConfig, np.ndarray, np.ndarray]:
    policy = small_policy()
    rng = np.random.default_rng(1)
    arrays = {
        "latent.0.weight": rng.standard_normal((6, 3)).astype(np.float32),
        "latent.0.bias": np.zeros(6, np.float32),
        "latent.1.weight": rng.standard_normal((4, 6)).astype(np.float32),
        "latent.1.bias": np.zeros(4, np.float32),
        "mu.weight": rng.standard_normal((2, 4)).astype(np.float32),
        "mu.bias": np.zeros(2, np.float32),
        "log_std": np.zeros((4, 2), np.float32),
    }
    return arrays, policy.config, np.array([-1.0, -1.0], np.float32), np.array([1.0, 1.0], np.float32)


ARRAY_NAMES = [
    "latent.0.weight",
    "latent.0.bias",
    "latent.1.weight",
    "latent.1.bias",
    "mu.weight",
    "mu.bias",
    "log_std",
]


def test_valid_inputs_load() -> None:
    arrays, config, low, high = valid_inputs()
    policy = SACActorPolicy.from_arrays(arrays, config, low, high)
    assert policy.config == config
    arrays["mu.bias"][:] = 100.0  # the policy holds its own copies
    assert np.all(np.abs(policy.act(np.zeros(3, np.float32))) < 1.0)


@pytest.mark.parametrize("name", [n for n in ARRAY_NAMES if n != "latent.0.weight"])
def test_from_arrays_rejects_wrong_shape(name: str) -> None:
    arrays, config, low, high = valid_inputs()
    arr = arrays[name]
    arrays[name] = np.zeros((*arr.shape[:-1], arr.shape[-1] + 1), np.float32)
    with pytest.raises(ValueError, match=re.escape(name)):
        SACActorPolicy.from_arrays(arrays, config, low, high)


def test_from_arrays_rejects_first_layer_mismatch() -> None:
    arrays, config, low, high = valid_inputs()
    arrays["latent.0.weight"] = np.zeros((5, 3), np.float32)
    with pytest.raises(ValueError, match=re.escape("latent.0.weight")):
        SACActorPolicy.from_arrays(arrays, config, low, high)
    arrays["latent.0.weight"] = np.zeros(18, np.float32)
    with pytest.raises(ValueError, match=re.escape("latent.0.weight")):
        SACActorPolicy.from_arrays(arrays, config, low, high)


def test_from_arrays_rejects_shared_std_shape_for_full_std() -> None:
    arrays, config, low, high = valid_inputs()
    arrays["log_std"] = np.zeros((4, 1), np.float32)
    with pytest.raises(ValueError, match="log_std"):
        SACActorPolicy.from_arrays(arrays, config, low, high)


@pytest.mark.parametrize("name", ARRAY_NAMES)
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_from_arrays_rejects_non_finite(name: str, bad: float) -> None:
    arrays, config, low, high = valid_inputs()
    arrays[name].flat[0] = bad
    with pytest.raises(ValueError, match=re.escape(name) + ".*NaN or inf"):
        SACActorPolicy.from_arrays(arrays, config, low, high)


def test_from_arrays_rejects_missing_extra_and_non_arrays() -> None:
    arrays, config, low, high = valid_inputs()
    del arrays["mu.bias"]
    with pytest.raises(ValueError, match=r"missing policy array\(s\): mu.bias"):
        SACActorPolicy.from_arrays(arrays, config, low, high)
    arrays, config, low, high = valid_inputs()
    arrays["latent.2.weight"] = np.zeros((3, 4), np.float32)
    with pytest.raises(ValueError, match=re.escape("latent.2.weight")):
        SACActorPolicy.from_arrays(arrays, config, low, high)
    arrays, config, low, high = valid_inputs()
    arrays["mu.bias"] = [0.0, 0.0]  # type: ignore[assignment]
    with pytest.raises(ValueError, match=r"mu\.bias must be a numpy array"):
        SACActorPolicy.from_arrays(arrays, config, low, high)
    arrays, config, low, high = valid_inputs()
    arrays["mu.bias"] = np.zeros(2, np.int64)
    with pytest.raises(ValueError, match=r"mu\.bias must be a floating-point array"):
        SACActorPolicy.from_arrays(arrays, config, low, high)


def test_from_arrays_rejects_bad_bounds() -> None:
    arrays, config, low, high = valid_inputs()
    with pytest.raises(ValueError, match="action_low has shape"):
        SACActorPolicy.from_arrays(arrays, config, np.zeros(3, np.float32), high)
    with pytest.raises(ValueError, match="action_high contains NaN or inf"):
        SACActorPolicy.from_arrays(arrays, config, low, np.array([1.0, np.inf], np.float32))
    with pytest.raises(ValueError, match="strictly below"):
        SACActorPolicy.from_arrays(arrays, config, low, np.array([1.0, -1.0], np.float32))
    with pytest.raises(ValueError, match="config must be a PolicyConfig"):
        SACActorPolicy.from_arrays(arrays, config.to_dict(), low, high)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- PolicyConfig


def test_config_round_trip() -> None:
    config = PolicyConfig(activation="silu", clip_mean=2, use_expln=True, full_std=False, net_arch=[64, 32])
    assert config.clip_mean == 2.0 and isinstance(config.clip_mean, float)
    assert config.net_arch == (64, 32)
    d = config.to_dict()
    assert d == {
        "activation": "silu",
        "clip_mean": 2.0,
        "use_expln": True,
        "full_std": False,
        "net_arch": [64, 32],
        "distribution": "sde_latent",
    }
    assert PolicyConfig.from_dict(json.loads(json.dumps(d))) == config
    assert hash(PolicyConfig.from_dict(d)) == hash(config)
    assert set(SUPPORTED_ACTIVATIONS) == set(ACTIVATIONS)


GOOD = {
    "activation": "relu",
    "clip_mean": 2.0,
    "use_expln": False,
    "full_std": True,
    "net_arch": [8],
    "distribution": "sde_latent",
}


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("activation", "softplus"),
        ("activation", "ReLU"),
        ("activation", 3),
        ("clip_mean", -1.0),
        ("clip_mean", float("nan")),
        ("clip_mean", float("inf")),
        ("clip_mean", "2.0"),
        ("clip_mean", True),
        ("use_expln", "yes"),
        ("use_expln", 1),
        ("full_std", None),
        ("net_arch", [0]),
        ("net_arch", [16, -1]),
        ("net_arch", [1.5]),
        ("net_arch", [True]),
        ("net_arch", "16"),
        ("net_arch", 16),
    ],
)
def test_config_from_dict_rejects_bad_values(key: str, value: object) -> None:
    d = dict(GOOD, **{key: value})
    with pytest.raises(ValueError, match=key):
        PolicyConfig.from_dict(d)


def test_config_from_dict_rejects_missing_and_unknown_keys() -> None:
    d = dict(GOOD)
    del d["full_std"]
    with pytest.raises(ValueError, match=r"missing key.*full_std"):
        PolicyConfig.from_dict(d)
    with pytest.raises(ValueError, match=r"unknown key.*log_std_init"):
        PolicyConfig.from_dict(dict(GOOD, log_std_init=-3.0))
    with pytest.raises(ValueError, match="mapping"):
        PolicyConfig.from_dict([("activation", "relu")])  # type: ignore[arg-type]
