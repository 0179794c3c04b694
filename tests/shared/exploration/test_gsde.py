"""gSDE math: SB3-equal std, the resample schedule, seeded draws and the noise variance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from stable_baselines3.common.distributions import StateDependentNoiseDistribution
from steady_shared.exploration.gsde import (
    GSDENoise,
    NoiseSchedule,
    noise_variance,
    sample_exploration_matrix,
    sde_std,
)

LATENT, ACTIONS = 6, 3


def log_std_values(full_std: bool, seed: int = 0) -> np.ndarray:
    """log_std with negative, zero and positive entries (both expln branches)."""
    rng = np.random.default_rng(seed)
    shape = (LATENT, ACTIONS if full_std else 1)
    values = rng.normal(0.0, 1.5, size=shape).astype(np.float32)
    values.flat[0] = 0.0
    values.flat[1] = 2.5
    values.flat[-1] = -3.0
    return values


def make_noise(seed: int, full_std: bool = True, use_expln: bool = False) -> GSDENoise:
    return GSDENoise(
        log_std_values(full_std),
        use_expln=use_expln,
        full_std=full_std,
        latent_dim=LATENT,
        action_dim=ACTIONS,
        seed=seed,
    )


# ---------------------------------------------------------------------------- sde_std vs SB3


@pytest.mark.parametrize("use_expln", [False, True])
@pytest.mark.parametrize("full_std", [False, True])
def test_sde_std_matches_sb3(use_expln: bool, full_std: bool) -> None:
    dist = StateDependentNoiseDistribution(
        ACTIONS, full_std=full_std, use_expln=use_expln, squash_output=True
    )
    dist.proba_distribution_net(latent_dim=LATENT)  # sets latent_sde_dim
    log_std = log_std_values(full_std)
    expected = dist.get_std(torch.tensor(log_std)).numpy()
    got = sde_std(log_std, use_expln=use_expln, full_std=full_std, latent_dim=LATENT, action_dim=ACTIONS)
    assert got.shape == (LATENT, ACTIONS) and got.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=0)


def test_sde_std_expln_formula() -> None:
    log_std = np.array([[-2.0], [0.0], [3.0]], dtype=np.float32)
    got = sde_std(log_std, use_expln=True, full_std=False, latent_dim=3, action_dim=2)
    expected = np.array([math.exp(-2.0), 1.0, math.log1p(3.0 + 1e-6) + 1.0])
    np.testing.assert_allclose(got, np.repeat(expected[:, None], 2, axis=1), rtol=1e-6)
    # expln stays finite where exp would overflow (SB3's mask product would give nan there)
    big = np.full((3, 1), 200.0, np.float32)
    assert np.isfinite(sde_std(big, use_expln=True, full_std=False, latent_dim=3, action_dim=2)).all()


def test_sde_std_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="expected \\(6, 3\\) for full_std"):
        sde_std(np.zeros((6, 1), np.float32), use_expln=False, full_std=True, latent_dim=6, action_dim=3)
    with pytest.raises(ValueError, match="expected \\(6, 1\\) for shared std"):
        sde_std(np.zeros((6, 3), np.float32), use_expln=False, full_std=False, latent_dim=6, action_dim=3)
    bad = np.zeros((6, 3), np.float32)
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        sde_std(bad, use_expln=True, full_std=True, latent_dim=6, action_dim=3)
    with pytest.raises(ValueError, match="latent_dim must be a positive integer"):
        sde_std(np.zeros((0, 3), np.float32), use_expln=False, full_std=True, latent_dim=0, action_dim=3)
    with pytest.raises(ValueError, match="floating-point"):
        sde_std(np.zeros((6, 3), np.int32), use_expln=False, full_std=True, latent_dim=6, action_dim=3)


# ---------------------------------------------------------------------------- schedule


def expected_redraw(step: int, n: int) -> bool:
    return step == 0 or (n > 0 and step % n == 0)


@pytest.mark.parametrize("n", [1, 3, 8, -1])
def test_schedule_changes_matrix_exactly_at_expected_steps(n: int) -> None:
    schedule = NoiseSchedule(n)
    noise = make_noise(seed=11)
    previous: np.ndarray | None = None
    draws = 0
    for _episode in range(2):
        for step in range(20):
            redraw = schedule.should_resample(step)
            assert redraw == expected_redraw(step, n), (step, n)
            if redraw:
                noise.resample()
                draws += 1
            theta = noise.exploration_matrix
            if previous is not None:
                if redraw:
                    assert theta is not previous and not np.array_equal(theta, previous), (step, n)
                else:
                    assert theta is previous and np.array_equal(theta, previous), (step, n)
            previous = theta
    per_episode = 1 if n == -1 else math.ceil(20 / n)
    assert draws == noise.resample_count == 2 * per_episode


def test_schedule_once_per_episode() -> None:
    schedule = NoiseSchedule(-1)
    assert schedule.sample_freq == -1
    assert [schedule.should_resample(t) for t in range(50)] == [True] + [False] * 49


@pytest.mark.parametrize("bad", [0, -2, -8, 1.5, True, "8", None])
def test_schedule_rejects_bad_sample_freq(bad: object) -> None:
    with pytest.raises(ValueError, match="sample_freq must be"):
        NoiseSchedule(bad)  # type: ignore[arg-type]


def test_schedule_rejects_negative_step() -> None:
    with pytest.raises(ValueError, match="counts from 0"):
        NoiseSchedule(4).should_resample(-1)


# ---------------------------------------------------------------------------- seeded noise state


def test_same_seed_same_matrices_different_seed_different() -> None:
    a, b, c = make_noise(5), make_noise(5), make_noise(6)
    for _ in range(5):
        ta, tb, tc = a.resample(), b.resample(), c.resample()
        np.testing.assert_array_equal(ta, tb)
        assert not np.array_equal(ta, tc)
    assert a.resample_count == 5


def test_draws_are_standard_normal_times_sigma() -> None:
    noise = make_noise(42, full_std=False, use_expln=True)
    rng = np.random.default_rng(42)
    for _ in range(3):
        expected = sample_exploration_matrix(noise.sigma, rng)
        got = noise.resample()
        np.testing.assert_array_equal(got, expected)
        assert got.dtype == np.float32 and got.shape == (LATENT, ACTIONS)
        # a shared std gives every action column the same scale per latent row
        assert noise.sigma.shape == (LATENT, ACTIONS)
        np.testing.assert_array_equal(noise.sigma[:, 0], noise.sigma[:, 2])


def test_set_log_std_applies_from_next_resample() -> None:
    noise = make_noise(3)
    first = noise.resample()
    noise.set_log_std(np.full((LATENT, ACTIONS), -20.0, np.float32))
    assert noise.exploration_matrix is first  # kept until the next resample
    np.testing.assert_allclose(noise.sigma, math.exp(-20.0), rtol=1e-6)
    second = noise.resample()
    assert np.abs(second).max() < 1e-7
    assert noise.resample_count == 2
    with pytest.raises(ValueError, match="log_std has shape"):
        noise.set_log_std(np.zeros((LATENT, 1), np.float32))


def test_noise_state_guards() -> None:
    noise = make_noise(0)
    with pytest.raises(RuntimeError, match="call resample"):
        _ = noise.exploration_matrix
    theta = noise.resample()
    with pytest.raises(ValueError):
        theta[0, 0] = 1.0  # read-only: holders of the matrix cannot corrupt it
    with pytest.raises(ValueError):
        noise.sigma[0, 0] = 1.0
    for bad_seed in (-1, 1.5, None):
        with pytest.raises(ValueError, match="seed"):
            GSDENoise(
                log_std_values(True),
                use_expln=False,
                full_std=True,
                latent_dim=LATENT,
                action_dim=ACTIONS,
                seed=bad_seed,  # type: ignore[arg-type]
            )


def test_sample_exploration_matrix_rejects_bad_sigma() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="non-negative"):
        sample_exploration_matrix(np.array([[0.1, -0.1]]), rng)
    with pytest.raises(ValueError, match="NaN or inf"):
        sample_exploration_matrix(np.array([[0.1, np.inf]]), rng)
    with pytest.raises(ValueError, match="latent_dim, action_dim"):
        sample_exploration_matrix(np.ones(3), rng)
    zero = sample_exploration_matrix(np.zeros((2, 2)), rng)
    assert zero.dtype == np.float32 and not zero.any()


# ---------------------------------------------------------------------------- variance


def test_noise_variance_formula() -> None:
    rng = np.random.default_rng(1)
    latent = rng.standard_normal(LATENT)
    sigma = rng.uniform(0.1, 1.0, (LATENT, ACTIONS))
    expected = np.array(
        [sum(latent[i] ** 2 * sigma[i, j] ** 2 for i in range(LATENT)) for j in range(ACTIONS)]
    )
    np.testing.assert_allclose(noise_variance(latent, sigma), expected, rtol=1e-12)
    batch = rng.standard_normal((4, LATENT))
    np.testing.assert_allclose(noise_variance(batch, sigma)[2], noise_variance(batch[2], sigma), rtol=1e-12)
    with pytest.raises(ValueError, match="latent has shape"):
        noise_variance(np.ones(LATENT + 1), sigma)


def test_empirical_noise_variance_matches_formula() -> None:
    """``latent @ theta`` over many draws has mean 0 and variance ``(latent**2) @ sigma**2``.

    With a known zero mean, ``sum(x**2) / var`` is chi-square with N degrees of freedom, so the
    relative standard error of the empirical variance is ``sqrt(2 / N)``; the bound is 5 standard
    errors (the seed is fixed, so this cannot flake; a wrong scale such as sigma instead of
    sigma**2 would be off by far more).
    """
    n_draws = 20_000
    sigma = sde_std(
        log_std_values(True), use_expln=True, full_std=True, latent_dim=LATENT, action_dim=ACTIONS
    )
    latent = np.array([0.5, -1.0, 2.0, 0.0, 1.5, -0.25])
    rng = np.random.default_rng(2024)
    samples = np.array([latent @ sample_exploration_matrix(sigma, rng) for _ in range(n_draws)])
    var = noise_variance(latent, sigma)
    empirical = np.mean(samples**2, axis=0)
    rel_se = math.sqrt(2.0 / n_draws)
    assert np.all(np.abs(empirical / var - 1.0) < 5 * rel_se), (empirical, var)
    mean_se = np.sqrt(var / n_draws)
    assert np.all(np.abs(samples.mean(axis=0)) < 5 * mean_se)
    # element-wise: each theta entry has std sigma (same standard-error argument, per entry)
    thetas = np.stack([sample_exploration_matrix(sigma, rng) for _ in range(n_draws)])
    ratio = np.mean(thetas.astype(np.float64) ** 2, axis=0) / sigma.astype(np.float64) ** 2
    assert np.all(np.abs(ratio - 1.0) < 5.5 * rel_se), ratio
