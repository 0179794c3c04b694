"""Each exploration strategy's defining property, measured on the actions its explorer produces."""

from __future__ import annotations

import numpy as np
import pytest
from steady_actor.control.explorers import (
    GaussianExplorer,
    GSDEExplorer,
    LowPassExplorer,
    NoNoiseExplorer,
    NormalExplorer,
    OUExplorer,
    ParamNoiseExplorer,
    make_explorer,
)
from steady_shared.exploration.lowpass import butterworth_gain
from steady_shared.exploration.ou import ou_autocorrelation
from steady_shared.exploration.strategies import STRATEGIES, Exploration, ExplorationError
from steady_shared.policies.sac_actor import PolicyConfig, SACActorPolicy

LOW = np.array([-1.0, -2.0], np.float32)
HIGH = np.array([1.0, 2.0], np.float32)


def policy(distribution: str, *, mu_bias: float = 0.0, obs_dim: int = 3, seed: int = 0) -> SACActorPolicy:
    rng = np.random.default_rng(seed)
    arrays = {
        "latent.0.weight": rng.normal(size=(8, obs_dim)).astype(np.float32) * 0.5,
        "latent.0.bias": rng.normal(size=8).astype(np.float32) * 0.1,
        "mu.weight": rng.normal(size=(2, 8)).astype(np.float32) * 0.3,
        "mu.bias": np.full(2, mu_bias, np.float32),
    }
    if distribution == "squashed_gaussian":
        arrays["log_std.weight"] = np.zeros((2, 8), np.float32)
        arrays["log_std.bias"] = np.full(2, -1.0, np.float32)
    else:
        rows = obs_dim if distribution == "sde_obs" else 8
        arrays["log_std"] = np.full((rows, 2), -1.0, np.float32)
    config = PolicyConfig(
        activation="tanh",
        clip_mean=2.0,
        use_expln=False,
        full_std=True,
        net_arch=[8],
        distribution=distribution,
    )
    return SACActorPolicy.from_arrays(arrays, config, LOW, HIGH)


def explorer(name: str, **params: object) -> object:
    return make_explorer(
        name, params, seed=3, low=LOW, high=HIGH, control_hz=50.0, env_dt=None, run_sample_freq=4
    )


def normalised(actions: np.ndarray) -> np.ndarray:
    return 2.0 * (actions - LOW) / (HIGH - LOW) - 1.0


def lag_correlation(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_gsde_matrix_is_constant_inside_each_window_and_redrawn_between() -> None:
    pi = policy("sde_latent")
    gsde = explorer("gsde", sample_freq=5)
    assert isinstance(gsde, GSDEExplorer)
    obs = np.array([0.3, -0.2, 0.1], np.float32)
    gsde.on_policy(pi)
    matrices = []
    for step in range(23):
        gsde.action(pi, obs, step)
        matrices.append(gsde.exploration_matrix)
    for step in range(1, 23):
        same = matrices[step] is matrices[step - 1]
        assert same == (step % 5 != 0), step
        if not same:
            assert not np.allclose(matrices[step], matrices[step - 1])
    # with a constant observation the action is constant inside a window: the smoothness of gSDE
    actions = np.array([gsde.action(pi, obs, s) for s in range(1, 5)])
    assert np.allclose(actions, actions[0])
    assert gsde.resamples == 5  # steps 0, 5, 10, 15 and 20


def test_original_sde_applies_the_matrix_to_the_observation() -> None:
    pi = policy("sde_obs")
    sde = explorer("sde_obs", sample_freq=-1)
    assert isinstance(sde, GSDEExplorer)
    obs = np.array([0.5, -1.0, 2.0], np.float32)
    action = sde.action(pi, obs, 0)
    theta = sde.exploration_matrix
    assert theta is not None and theta.shape == (3, 2)
    pre = pi.mean_actions(pi.latent(obs)) + obs @ theta
    expected = LOW + 0.5 * (np.tanh(pre) + 1.0) * (HIGH - LOW)
    np.testing.assert_allclose(action, expected, atol=1e-6)


def test_unstructured_noise_is_uncorrelated_step_to_step() -> None:
    pi = policy("squashed_gaussian")
    gauss = explorer("gaussian")
    assert isinstance(gauss, GaussianExplorer)
    obs = np.zeros(3, np.float32)
    actions = normalised(np.array([gauss.action(pi, obs, s) for s in range(4000)]))
    bound = 4.0 / np.sqrt(len(actions))  # 4 standard errors of a zero autocorrelation
    for dim in range(2):
        assert abs(lag_correlation(actions[:, dim], 1)) < bound
        assert actions[:, dim].std() > 0.1


@pytest.mark.parametrize("distribution", ["squashed_gaussian", "deterministic"])
def test_normal_action_noise_is_sb3s_on_the_deterministic_action(distribution: str) -> None:
    """SB3's NormalActionNoise: sigma * N(0, 1) added to tanh(mu(s)) in [-1, 1], drawn afresh every step
    (SAC's and TD3's deterministic actor alike), clipped to the bounds."""
    pi = policy("squashed_gaussian")
    if distribution == "deterministic":  # TD3's actor: the same network without a std head
        arrays = {k: v for k, v in pi.arrays.items() if not k.startswith("log_std")}
        config = PolicyConfig("tanh", 0.0, False, True, [8], distribution)
        pi = SACActorPolicy.from_arrays(arrays, config, LOW, HIGH)
    normal = explorer("normal", sigma=0.1)
    assert isinstance(normal, NormalExplorer)
    obs = np.zeros(3, np.float32)
    noise = normalised(np.array([normal.action(pi, obs, s) for s in range(20000)])) - normalised(pi.act(obs))
    assert noise.std(axis=0) == pytest.approx([0.1, 0.1], rel=0.03)
    assert np.abs(noise.mean(axis=0)).max() < 4 * 0.1 / np.sqrt(len(noise))
    assert abs(lag_correlation(noise[:, 0], 1)) < 4.0 / np.sqrt(len(noise))
    wide = explorer("normal", sigma=5.0)
    actions = np.array([wide.action(pi, obs, s) for s in range(200)])
    assert (actions >= LOW).all() and (actions <= HIGH).all()


def test_ou_noise_has_the_autocorrelation_its_parameters_predict() -> None:
    pi = policy("squashed_gaussian")
    ou = explorer("ou", sigma=0.05, theta=0.5, dt=0.1)
    assert isinstance(ou, OUExplorer)
    obs = np.zeros(3, np.float32)
    mu = normalised(pi.act(obs))
    noise = normalised(np.array([ou.action(pi, obs, s) for s in range(40000)])) - mu
    for lag in (1, 5, 20):
        predicted = ou_autocorrelation(0.5, 0.1, lag)
        assert lag_correlation(noise[:, 0], lag) == pytest.approx(predicted, abs=0.05), lag
    ou.start_episode()
    assert np.allclose(ou.noise.state, 0.0)


def test_parameter_noise_moves_its_scale_toward_the_target_distance() -> None:
    pi = policy("squashed_gaussian")
    rng = np.random.default_rng(0)
    states = rng.normal(size=(64, 3)).astype(np.float32)

    def run(initial: float) -> list[float]:
        noise = explorer(
            "param_noise", sigma=initial, desired_action_stddev=0.1, adoption_coefficient=1.05, sample_freq=8
        )
        assert isinstance(noise, ParamNoiseExplorer)
        distances = []
        for step in range(8 * 400):
            noise.action(pi, states[step % 64], step % 400)
            if step % 8 == 7:
                distances.append(noise.last_distance)
        return [d for d in distances if np.isfinite(d)]

    too_small, too_large = run(0.001), run(3.0)
    assert np.mean(too_small[:20]) < 0.05 and np.mean(too_large[:20]) > 0.2
    assert np.mean(too_small[-100:]) == pytest.approx(0.1, rel=0.4)
    assert np.mean(too_large[-100:]) == pytest.approx(0.1, rel=0.4)


def test_parameter_noise_acts_with_the_perturbed_weights_and_keeps_them_inside_a_window() -> None:
    pi = policy("squashed_gaussian")
    noise = explorer("param_noise", sample_freq=4)
    assert isinstance(noise, ParamNoiseExplorer)
    obs = np.array([0.2, 0.1, -0.3], np.float32)
    first = noise.action(pi, obs, 0)
    assert noise.perturbed is not None and not np.allclose(first, pi.act(obs))
    assert np.array_equal(noise.action(pi, obs, 1), first)
    assert not np.array_equal(noise.action(pi, obs, 4), first)
    assert set(pi.arrays) == set(noise.perturbed.arrays)
    np.testing.assert_array_equal(noise.perturbed.arrays["log_std.bias"], pi.arrays["log_std.bias"])


def test_no_noise_is_exactly_mu() -> None:
    pi = policy("squashed_gaussian")
    none = explorer("none")
    assert isinstance(none, NoNoiseExplorer)
    for s, obs in enumerate(np.random.default_rng(1).normal(size=(20, 3)).astype(np.float32)):
        assert np.array_equal(none.action(pi, obs, s), pi.act(obs))


def test_lowpass_attenuates_the_unstructured_noise_like_its_filter() -> None:
    pi = policy("squashed_gaussian")
    raw, filtered = explorer("gaussian"), explorer("lowpass", cutoff_hz=2.0, order=2)
    assert isinstance(filtered, LowPassExplorer) and filtered.filter.sample_hz == 50.0
    obs = np.zeros(3, np.float32)
    a_raw = normalised(np.array([raw.action(pi, obs, s) for s in range(6000)]))
    a_low = normalised(np.array([filtered.action(pi, obs, s) for s in range(6000)]))
    # same seed, same draws: the filtered stream is the raw one through the Butterworth filter, so
    # its high-frequency power drops by the filter's gain squared
    spectrum_raw = np.abs(np.fft.rfft(a_raw[500:, 0] - a_raw[500:, 0].mean())) ** 2
    spectrum_low = np.abs(np.fft.rfft(a_low[500:, 0] - a_low[500:, 0].mean())) ** 2
    freqs = np.fft.rfftfreq(5500, d=1 / 50.0)
    band = (freqs > 9.0) & (freqs < 11.0)
    ratio = np.sqrt(spectrum_low[band].sum() / spectrum_raw[band].sum())
    assert ratio == pytest.approx(butterworth_gain(10.0, order=2, cutoff_hz=2.0, sample_hz=50.0), rel=0.1)
    assert np.abs(np.diff(a_low, axis=0)).mean() < 0.2 * np.abs(np.diff(a_raw, axis=0)).mean()


def test_lowpass_rate_comes_from_the_env_when_unpaced() -> None:
    low = make_explorer("lowpass", {}, seed=0, low=LOW, high=HIGH, control_hz=0.0, env_dt=1 / 60)
    assert isinstance(low, LowPassExplorer) and low.filter.sample_hz == pytest.approx(60.0)
    with pytest.raises(ValueError, match="sampling rate"):
        make_explorer("lowpass", {}, seed=0, low=LOW, high=HIGH, control_hz=0.0, env_dt=None)


def test_reseed_restarts_the_noise_stream() -> None:
    pi = policy("squashed_gaussian")
    gauss = explorer("gaussian")
    obs = np.zeros(3, np.float32)
    first = [gauss.action(pi, obs, s) for s in range(5)]
    gauss.reseed(3)
    assert gauss.resamples == 0 and gauss.noise_seed == 3
    np.testing.assert_array_equal(np.array([gauss.action(pi, obs, s) for s in range(5)]), np.array(first))


@pytest.mark.parametrize(
    ("name", "params", "needle"),
    [
        ("gsde", {"sigma": 0.1}, "unknown parameter"),
        ("ou", {"sigma": -1.0}, "sigma: must be > 0"),
        ("gsde", {"sample_freq": 0}, "sample_freq"),
        ("gsde", {"sample_freq": 2.5}, "expected an integer"),
        ("lowpass", {"order": 20}, "order"),
        ("param_noise", {"adoption_coefficient": 0.9}, "adoption_coefficient"),
        ("nope", {}, "unknown exploration strategy"),
        ("ou", {"theta": "x"}, "expected a number"),
    ],
)
def test_bad_strategies_and_parameters_are_refused_by_name(name: str, params: dict, needle: str) -> None:
    with pytest.raises(ExplorationError, match=needle):
        Exploration.parse(name, params, sde_sample_freq=0)


def test_every_strategy_has_an_explorer_and_a_label() -> None:
    pi = {d: policy(d) for d in ("sde_latent", "sde_obs", "squashed_gaussian")}
    for name in STRATEGIES:
        spec = Exploration.parse(name, sde_sample_freq=8)
        ex = explorer(name)
        action = ex.action(pi[spec.distribution], np.zeros(3, np.float32), 0)
        assert action.shape == (2,) and np.all(action >= LOW) and np.all(action <= HIGH)
    assert Exploration.parse("gsde", {"sample_freq": -1}).label() == "gsde-episodic"
    assert Exploration.parse("gsde", {"sample_freq": 8}).label() == "gsde-8"
    assert Exploration.parse("ou").label() == "ou"
