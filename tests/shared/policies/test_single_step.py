"""The policies' single-observation path (SingleStep: biases folded into the products, mu and the
noise from one product, the exploration matrix kept between calls) against their batched path, which
computes every product apart, for SAC's actor and PPO / A2C's actor-critic; and the rule for when a
matrix is reused."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from steady_shared.policies.actor_critic import ActorCriticConfig, ActorCriticPolicy
from steady_shared.policies.sac_actor import (
    DISTRIBUTIONS,
    SUPPORTED_ACTIVATIONS,
    PolicyConfig,
    SACActorPolicy,
)

from tests.float32 import assert_f32_close

OBS_DIM, ACTION_DIM = 5, 3
ARCHS: list[list[int]] = [[], [7], [9, 6], [8, 6, 4]]
LOW = np.array([-2.0, 0.0, -1.0], dtype=np.float32)
HIGH = np.array([1.0, 3.0, 1.0], dtype=np.float32)


def linear(rng: np.random.Generator, name: str, out_dim: int, in_dim: int) -> dict[str, np.ndarray]:
    """Random torch-layout ``name.weight`` ``[out, in]`` and ``name.bias`` ``[out]``."""
    return {
        f"{name}.weight": rng.standard_normal((out_dim, in_dim)).astype(np.float32),
        f"{name}.bias": rng.standard_normal(out_dim).astype(np.float32),
    }


def hidden(rng: np.random.Generator, prefix: str, arch: list[int]) -> tuple[dict[str, np.ndarray], int]:
    """The hidden layers ``prefix.{i}`` from the observation, and the size of the last one."""
    arrays: dict[str, np.ndarray] = {}
    in_dim = OBS_DIM
    for i, out_dim in enumerate(arch):
        arrays |= linear(rng, f"{prefix}.{i}", out_dim, in_dim)
        in_dim = out_dim
    return arrays, in_dim


def make_policy(net_arch: list[int], activation: str, distribution: str, clip_mean: float) -> SACActorPolicy:
    rng = np.random.default_rng(len(net_arch) * 100 + SUPPORTED_ACTIVATIONS.index(activation))
    arrays, in_dim = hidden(rng, "latent", net_arch)
    arrays |= linear(rng, "mu", ACTION_DIM, in_dim)
    if distribution == "squashed_gaussian":
        arrays |= linear(rng, "log_std", ACTION_DIM, in_dim)
    elif distribution != "deterministic":
        rows = OBS_DIM if distribution == "sde_obs" else in_dim
        arrays["log_std"] = np.full((rows, ACTION_DIM), -0.5, dtype=np.float32)
    config = PolicyConfig(
        activation=activation,
        clip_mean=clip_mean,
        use_expln=False,
        full_std=True,
        net_arch=net_arch,
        distribution=distribution,
    )
    return SACActorPolicy.from_arrays(arrays, config, LOW, HIGH)


@pytest.mark.parametrize(
    ("net_arch", "activation", "distribution"),
    list(itertools.product(ARCHS, SUPPORTED_ACTIVATIONS, DISTRIBUTIONS)),
)
def test_one_observation_matches_the_batched_products(
    net_arch: list[int], activation: str, distribution: str
) -> None:
    policy = make_policy(net_arch, activation, distribution, clip_mean=1.5)
    rng = np.random.default_rng(7)
    batch = (3.0 * rng.standard_normal((16, OBS_DIM))).astype(np.float32)
    matrices = [None]
    if policy.noise_dim:
        noise = policy.new_noise(3)
        matrices += [noise.resample(), noise.resample()]
    for theta in matrices:
        expected = policy.act(batch, theta)
        for i, obs in enumerate(batch):
            assert_f32_close(policy.act(obs, theta), expected[i], scale=3.0)
        latents = policy.latent(batch)
        for i, obs in enumerate(batch):
            assert_f32_close(policy.latent(obs), latents[i], scale=float(np.abs(latents).max()) + 1.0)


def test_without_a_clip_the_mean_is_unbounded_in_both_paths() -> None:
    policy = make_policy([6], "relu", "sde_latent", clip_mean=0.0)
    obs = np.full(OBS_DIM, 50.0, dtype=np.float32)
    theta = policy.new_noise(0).resample()
    assert_f32_close(policy.act(obs, theta), policy.act(obs[None, :], theta)[0], scale=3.0)


def test_a_matrix_the_caller_may_change_is_read_again_at_every_call() -> None:
    policy = make_policy([9, 6], "relu", "sde_latent", clip_mean=2.0)
    obs = np.linspace(-1.0, 1.0, OBS_DIM, dtype=np.float32)
    mine = np.zeros((6, ACTION_DIM), dtype=np.float32)  # writeable: may change between calls
    first = policy.act(obs, mine)
    mine[:] = 0.7
    changed = policy.act(obs, mine)
    assert not np.allclose(first, changed)
    assert_f32_close(changed, policy.act(obs[None, :], mine)[0], scale=3.0)

    # a read-only view does not own its memory: the owner can still change it
    base = np.zeros((6, ACTION_DIM), dtype=np.float32)
    view = base.view()
    view.flags.writeable = False
    before = policy.act(obs, view)
    base[:] = -0.7
    after = policy.act(obs, view)
    assert not np.allclose(before, after)
    assert_f32_close(after, policy.act(obs[None, :], base)[0], scale=3.0)


def test_each_new_gsde_matrix_is_taken_and_the_previous_one_is_not_kept() -> None:
    policy = make_policy([9, 6], "tanh", "sde_latent", clip_mean=2.0)
    obs = np.linspace(-1.0, 1.0, OBS_DIM, dtype=np.float32)
    noise = policy.new_noise(11)
    first = noise.resample()
    a1 = policy.act(obs, first)
    second = noise.resample()
    a2 = policy.act(obs, second)
    assert not np.allclose(a1, a2)
    assert_f32_close(a2, policy.act(obs[None, :], second)[0], scale=3.0)
    np.testing.assert_array_equal(policy.act(obs, first), a1)  # back to the first one
    np.testing.assert_array_equal(policy.act(obs, None), policy.deterministic_action(obs))


def test_a_wrongly_shaped_matrix_is_refused_after_a_good_one_was_reused() -> None:
    policy = make_policy([9, 6], "relu", "sde_latent", clip_mean=2.0)
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    theta = policy.new_noise(0).resample()
    policy.act(obs, theta)
    policy.act(obs, theta)
    with pytest.raises(ValueError, match=r"exploration matrix has shape \(5, 3\), expected \(6, 3\)"):
        policy.act(obs, np.zeros((5, 3), dtype=np.float32))
    bad = np.full((6, ACTION_DIM), np.nan, dtype=np.float32)
    bad.flags.writeable = False
    with pytest.raises(ValueError, match="non-finite action"):
        policy.act(obs, bad)
    np.testing.assert_array_equal(policy.act(obs, theta), policy.act(obs, theta))


@pytest.mark.parametrize("net_arch", ARCHS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_observation_is_refused_wherever_it_is(net_arch: list[int], bad: float) -> None:
    policy = make_policy(net_arch, "relu", "sde_latent", clip_mean=2.0)
    arrays = dict(policy.arrays)
    if net_arch:  # a weight of 0 from the bad input to the first unit: inf * 0 is still NaN
        first = arrays["latent.0.weight"].copy()
        first[0, :] = 0.0
        first[1:, :] = -np.abs(first[1:, :])  # +inf in: -inf at every other unit, 0 after the ReLU
        arrays["latent.0.weight"] = first
    policy = SACActorPolicy.from_arrays(arrays, policy.config, policy.action_low, policy.action_high)
    theta = policy.new_noise(0).resample()
    for position in range(OBS_DIM):
        obs = np.zeros(OBS_DIM, dtype=np.float32)
        obs[position] = bad
        with np.errstate(invalid="ignore"):  # numpy's warning from the first product
            for single in (True, False):
                x = obs if single else obs[None, :]
                with pytest.raises(ValueError, match="observation contains NaN or inf"):
                    policy.act(x, theta)
                with pytest.raises(ValueError, match="observation contains NaN or inf"):
                    policy.act(x, None)
                with pytest.raises(ValueError, match="observation contains NaN or inf"):
                    policy.latent(x)
    good = np.ones(OBS_DIM, dtype=np.float32)
    assert np.isfinite(policy.act(good, theta)).all()  # the refusals left nothing behind


def test_a_finite_observation_too_large_for_the_first_layer_is_named_as_such() -> None:
    policy = make_policy([9, 6], "relu", "sde_latent", clip_mean=2.0)
    arrays = dict(policy.arrays)
    first = arrays["latent.0.weight"].copy()
    first[0, :] = 1.0  # 5 x 3e38 overflows float32 at the first unit
    arrays["latent.0.weight"] = first
    policy = SACActorPolicy.from_arrays(arrays, policy.config, policy.action_low, policy.action_high)
    obs = np.full(OBS_DIM, 3e38, dtype=np.float32)
    expected = r"observation overflows the policy's first layer \(largest magnitude 3e\+38\)"
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError, match=expected):
        policy.act(obs, policy.new_noise(0).resample())


def make_actor_critic(
    pi_arch: list[int], activation: str, *, use_sde: bool, squash: bool
) -> ActorCriticPolicy:
    rng = np.random.default_rng(len(pi_arch) + 10 * SUPPORTED_ACTIVATIONS.index(activation))
    arrays, in_dim = hidden(rng, "pi", pi_arch)
    arrays |= linear(rng, "vf.0", 4, OBS_DIM)
    arrays |= linear(rng, "mu", ACTION_DIM, in_dim)
    arrays |= linear(rng, "value", 1, 4)
    arrays["log_std"] = np.full((in_dim, ACTION_DIM) if use_sde else ACTION_DIM, -1.0, dtype=np.float32)
    config = ActorCriticConfig(activation, pi_arch, [4], use_sde=use_sde, squash_output=squash)
    return ActorCriticPolicy.from_arrays(arrays, config, LOW, HIGH)


@pytest.mark.parametrize(
    ("pi_arch", "activation", "squash"),
    list(itertools.product(ARCHS, SUPPORTED_ACTIVATIONS, [False, True])),
)
def test_actor_critic_one_observation_matches_the_batched_products(
    pi_arch: list[int], activation: str, squash: bool
) -> None:
    policy = make_actor_critic(pi_arch, activation, use_sde=True, squash=squash)
    rng = np.random.default_rng(5)
    batch = (3.0 * rng.standard_normal((16, OBS_DIM))).astype(np.float32)
    noise = policy.new_noise(2)
    for theta in (noise.resample(), noise.resample()):
        expected = policy.sde_action(batch, theta)
        for i, obs in enumerate(batch):
            assert_f32_close(
                policy.sde_action(obs, theta), expected[i], scale=float(np.abs(expected).max()) + 1.0
            )
    means = policy.mean_action(batch)
    for i, obs in enumerate(batch):
        single = policy.mean_action(obs)
        assert_f32_close(single, means[i], scale=float(np.abs(means).max()) + 1.0)
        assert not np.shares_memory(single, policy.mean_action(batch[0]))  # not a reused buffer


def test_actor_critic_refuses_a_bad_matrix_or_observation_after_a_good_one_was_reused() -> None:
    policy = make_actor_critic([9, 6], "tanh", use_sde=True, squash=False)
    obs = np.ones(OBS_DIM, dtype=np.float32)
    theta = policy.new_noise(0).resample()
    first = policy.sde_action(obs, theta)
    np.testing.assert_array_equal(policy.sde_action(obs, theta), first)
    bad = np.full((6, ACTION_DIM), np.inf, dtype=np.float32)
    bad.flags.writeable = False
    with pytest.raises(ValueError, match="exploration matrix contains NaN or inf"):
        policy.sde_action(obs, bad)
    nan_obs = obs.copy()
    nan_obs[2] = np.nan
    with np.errstate(invalid="ignore"), pytest.raises(ValueError, match="observation contains NaN or inf"):
        policy.sde_action(nan_obs, theta)
    with np.errstate(invalid="ignore"), pytest.raises(ValueError, match="observation contains NaN or inf"):
        policy.mean_action(nan_obs)
    np.testing.assert_array_equal(policy.sde_action(obs, theta), first)
    gaussian = make_actor_critic([9, 6], "tanh", use_sde=False, squash=False)
    assert_f32_close(gaussian.mean_action(obs), gaussian.mean_action(obs[None, :])[0], scale=3.0)
