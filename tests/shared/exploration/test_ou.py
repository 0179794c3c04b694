"""Ornstein–Uhlenbeck noise: SB3's recurrence, its AR(1) autocorrelation and stationary std, seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from steady_shared.exploration.ou import OrnsteinUhlenbeckNoise, ou_autocorrelation, ou_stationary_std

# Tolerances below are Z_TOL standard errors of the estimator for the stream's length; a correct
# implementation fails one of these checks with probability far below 1e-5 (and the seeds are fixed).
Z_TOL = 5.0


def _stream(noise: OrnsteinUhlenbeckNoise, n: int) -> np.ndarray:
    return np.array([noise.sample() for _ in range(n)], dtype=np.float64)


def _bartlett_se(phi: float, lag: int, n: int) -> float:
    """Standard error of the sample autocorrelation at ``lag`` of an AR(1) with coefficient ``phi``.

    Bartlett's formula for an AR(1): ``n * Var(r_k) ~ (1 + phi^2)(1 - phi^2k) / (1 - phi^2) - 2k phi^2k``.
    """
    p2 = phi * phi
    var = ((1 + p2) * (1 - p2**lag) / (1 - p2) - 2 * lag * p2**lag) / n
    return math.sqrt(var)


def _autocorr(x: np.ndarray, lag: int) -> float:
    """Sample autocorrelation of a zero-mean stream (the OU mean is known to be 0)."""
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


@pytest.mark.parametrize(
    ("theta", "dt", "lags"),
    [
        (10.0, 1e-2, (1, 2, 5, 10)),  # phi = 0.9
        (0.15, 1e-2, (1, 10, 100)),  # SB3 defaults, phi = 0.9985
    ],
)
def test_empirical_autocorrelation_matches_the_ar1_prediction(
    theta: float, dt: float, lags: tuple[int, ...]
) -> None:
    action_dim, n = 2, 100_000
    noise = OrnsteinUhlenbeckNoise(action_dim, sigma=0.3, theta=theta, dt=dt, seed=7)
    burn_in = math.ceil(10 / (theta * dt))  # ten time constants: the start at 0 is forgotten
    samples = _stream(noise, burn_in + n)[burn_in:]
    phi = 1 - theta * dt
    for lag in lags:
        expected = ou_autocorrelation(theta, dt, lag)
        assert expected == pytest.approx(phi**lag, rel=1e-12)
        se = _bartlett_se(phi, lag, n)
        for j in range(action_dim):
            measured = _autocorr(samples[:, j], lag)
            assert abs(measured - expected) < Z_TOL * se, (lag, j, measured, expected, se)


def test_empirical_std_matches_the_stationary_std() -> None:
    theta, dt, sigma, n = 20.0, 1e-2, 0.5, 100_000
    noise = OrnsteinUhlenbeckNoise(3, sigma=sigma, theta=theta, dt=dt, seed=3)
    samples = _stream(noise, 100 + n)[100:]
    expected = ou_stationary_std(sigma, theta, dt)
    assert noise.stationary_std == expected
    assert expected == pytest.approx(math.sqrt(sigma**2 * dt / (1 - (1 - theta * dt) ** 2)), rel=1e-12)
    # Var of the sample variance of an AR(1): 2 s^4 (1 + phi^2) / ((1 - phi^2) n); delta method for the std.
    phi = 1 - theta * dt
    rel_se = 0.5 * math.sqrt(2 * (1 + phi**2) / ((1 - phi**2) * n))
    measured = np.sqrt(np.mean(np.square(samples), axis=0))
    np.testing.assert_array_less(np.abs(measured / expected - 1), Z_TOL * rel_se)


def test_continuous_limit_of_the_closed_forms() -> None:
    assert ou_stationary_std(0.2, 0.15, 1e-9) == pytest.approx(0.2 / math.sqrt(0.3), rel=1e-8)
    assert ou_autocorrelation(0.15, 1e-6, 10**6) == pytest.approx(math.exp(-0.15), rel=1e-6)
    assert ou_autocorrelation(0.15, 1e-2, 0) == 1.0


def test_matches_sb3_given_the_same_normal_draws(monkeypatch: pytest.MonkeyPatch) -> None:
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    action_dim, seed = 3, 11
    ours = OrnsteinUhlenbeckNoise(action_dim, sigma=0.2, theta=0.15, dt=1e-2, seed=seed)
    sb3 = OrnsteinUhlenbeckActionNoise(mean=np.zeros(action_dim), sigma=0.2 * np.ones(action_dim))
    # SB3 draws from the global np.random.normal: feed it the stream our generator will draw.
    rng = np.random.default_rng(seed)
    monkeypatch.setattr(np.random, "normal", lambda size: rng.standard_normal(size))
    for step in range(500):
        if step == 300:
            ours.reset()
            sb3.reset()
        expected = sb3()
        got = ours.sample()
        assert got.dtype == np.float32 and expected.dtype == np.float32
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(ours.state, sb3.noise_prev)


def test_sample_is_float32_and_follows_the_recurrence() -> None:
    noise = OrnsteinUhlenbeckNoise(4, sigma=0.7, theta=2.0, dt=0.05, seed=5)
    rng = np.random.default_rng(5)
    x = np.zeros(4)
    for _ in range(50):
        x = x + 2.0 * (0.0 - x) * 0.05 + 0.7 * math.sqrt(0.05) * rng.standard_normal(4)
        out = noise.sample()
        assert out.shape == (4,) and out.dtype == np.float32
        np.testing.assert_allclose(out, x.astype(np.float32), rtol=1e-6, atol=1e-7)


def test_reset_returns_to_zero() -> None:
    noise = OrnsteinUhlenbeckNoise(2, seed=0)
    for _ in range(20):
        noise.sample()
    assert np.any(noise.state != 0)
    noise.reset()
    np.testing.assert_array_equal(noise.state, np.zeros(2))
    # The first sample after reset is one step from 0: sigma * sqrt(dt) * eps.
    first = noise.sample()
    assert np.all(np.abs(first) < 0.2 * math.sqrt(1e-2) * 8)


def test_seeding_is_reproducible_and_seeds_differ() -> None:
    a = _stream(OrnsteinUhlenbeckNoise(3, seed=42), 100)
    b = _stream(OrnsteinUhlenbeckNoise(3, seed=42), 100)
    c = _stream(OrnsteinUhlenbeckNoise(3, seed=43), 100)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_state_is_read_only() -> None:
    noise = OrnsteinUhlenbeckNoise(2, seed=0)
    noise.sample()
    with pytest.raises(ValueError):
        noise.state[0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"action_dim": 0}, "action_dim"),
        ({"action_dim": True}, "action_dim"),
        ({"sigma": -0.1}, "sigma"),
        ({"sigma": float("nan")}, "sigma"),
        ({"theta": -1.0}, "theta"),
        ({"dt": 0.0}, "dt"),
        ({"theta": 100.0, "dt": 0.05}, "theta \\* dt"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"sigma": "0.2"}, "sigma"),
    ],
)
def test_bad_arguments_name_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"action_dim": 2, "seed": 0, **kwargs}
    with pytest.raises(ValueError, match=field):
        OrnsteinUhlenbeckNoise(**args)


def test_closed_forms_validate() -> None:
    with pytest.raises(ValueError, match="random walk"):
        ou_stationary_std(0.2, 0.0, 1e-2)
    with pytest.raises(ValueError, match="lag"):
        ou_autocorrelation(0.15, 1e-2, -1)
    with pytest.raises(ValueError, match="lag"):
        ou_autocorrelation(0.15, 1e-2, 1.5)
    with pytest.raises(ValueError, match="dt"):
        ou_autocorrelation(0.15, -1.0, 1)
