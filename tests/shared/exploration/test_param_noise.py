"""Adaptive parameter-space noise: the scale converges to the target distance, seeded draws, named arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest
from steady_shared.exploration.param_noise import AdaptiveParamNoise, action_distance


@pytest.mark.parametrize("initial_stddev", [0.2, 1e-3, 3.0])
@pytest.mark.parametrize("gain", [4.0, 0.5])
def test_closed_loop_converges_to_the_scale_that_gives_the_target_distance(
    initial_stddev: float, gain: float
) -> None:
    # distance = gain * stddev: the fixed point is stddev* = desired / gain.
    desired, coef = 0.2, 1.01
    noise = AdaptiveParamNoise(
        initial_stddev=initial_stddev, desired_action_stddev=desired, adoption_coefficient=coef, seed=0
    )
    target = desired / gain
    steps_needed = math.ceil(abs(math.log(target / initial_stddev)) / math.log(coef)) + 1
    history = []
    for _ in range(steps_needed + 200):
        previous = noise.current_stddev
        new = noise.adapt(gain * previous)
        # Every step moves toward the fixed point (or across it by at most one factor).
        assert abs(math.log(new / target)) <= max(abs(math.log(previous / target)), math.log(coef)) + 1e-12
        history.append(new)
    settled = np.array(history[steps_needed:])
    assert np.all(settled >= target / coef * (1 - 1e-12))
    assert np.all(settled <= target * coef * (1 + 1e-12))


def test_adapt_direction_and_factor() -> None:
    noise = AdaptiveParamNoise(
        initial_stddev=0.5, desired_action_stddev=0.1, adoption_coefficient=1.1, seed=0
    )
    assert noise.adapt(0.2) == pytest.approx(0.5 / 1.1)  # too far: shrink
    assert noise.adapt(0.05) == pytest.approx(0.5)  # too close: grow
    assert noise.adapt(0.1) == pytest.approx(0.5 * 1.1)  # equality grows, as in baselines
    noise.reset()
    assert noise.current_stddev == 0.5


def _mlp(params: dict[str, np.ndarray], obs: np.ndarray) -> np.ndarray:
    hidden = np.maximum(obs @ params["latent.0.weight"].T + params["latent.0.bias"], 0.0)
    return np.tanh(hidden @ params["mu.weight"].T + params["mu.bias"])


def test_real_perturbation_loop_keeps_the_action_distance_at_the_target() -> None:
    rng = np.random.default_rng(0)
    obs_dim, hidden, action_dim, batch = 6, 64, 3, 256
    params = {
        "latent.0.weight": (rng.normal(size=(hidden, obs_dim)) / math.sqrt(obs_dim)).astype(np.float32),
        "latent.0.bias": np.zeros(hidden, dtype=np.float32),
        "mu.weight": (rng.normal(size=(action_dim, hidden)) / math.sqrt(hidden)).astype(np.float32),
        "mu.bias": np.zeros(action_dim, dtype=np.float32),
        "log_std": np.full((hidden, action_dim), -2.0, dtype=np.float32),
    }
    states = rng.normal(size=(batch, obs_dim))
    desired = 0.1
    noise = AdaptiveParamNoise(initial_stddev=0.2, desired_action_stddev=desired, seed=1)
    names = ["latent.0.weight", "latent.0.bias", "mu.weight", "mu.bias"]
    distances = []
    for _ in range(1500):
        perturbed = noise.perturb(params, names)
        assert perturbed["log_std"] is params["log_std"]
        distance = action_distance(_mlp(params, states), _mlp(perturbed, states))
        noise.adapt(distance)
        distances.append(distance)
    # The rule tracks the median: after the ~200 steps it needs to get there, half the distances are
    # above the target and half below, so the median sits at the target (one draw scatters by ~18%).
    late = np.array(distances[500:])
    assert np.median(late) == pytest.approx(desired, rel=0.05)
    assert 0.4 < np.mean(late > desired) < 0.6


def test_perturb_changes_only_the_named_arrays_and_never_the_inputs() -> None:
    arrays: dict[str, np.ndarray] = {
        "w": np.arange(6, dtype=np.float64).reshape(2, 3),
        "b": np.zeros(2, dtype=np.float32),
        "log_std": np.full((3, 1), -1.0, dtype=np.float32),
    }
    originals = {k: v.copy() for k, v in arrays.items()}
    noise = AdaptiveParamNoise(initial_stddev=0.3, seed=4)
    out = noise.perturb(arrays, {"w", "b"})
    assert list(out) == list(arrays)
    assert out["log_std"] is arrays["log_std"]
    for key in ("w", "b"):
        assert out[key].dtype == np.float32 and out[key].shape == arrays[key].shape
        assert not np.shares_memory(out[key], arrays[key])
        assert np.all(out[key] != arrays[key].astype(np.float32))
    for key, value in arrays.items():
        np.testing.assert_array_equal(value, originals[key])
        assert value.dtype == originals[key].dtype


def test_perturbation_has_the_current_scale() -> None:
    arrays = {"w": np.zeros((200, 200), dtype=np.float32)}
    noise = AdaptiveParamNoise(initial_stddev=0.2, seed=0)
    for _ in range(50):
        noise.adapt(1.0)
    out = noise.perturb(arrays, ["w"])["w"]
    n = out.size
    # Std of a sample std of n normals is ~ sigma / sqrt(2n); 5 of those.
    assert np.std(out) == pytest.approx(noise.current_stddev, abs=5 * noise.current_stddev / math.sqrt(2 * n))
    assert abs(np.mean(out)) < 5 * noise.current_stddev / math.sqrt(n)


def test_perturb_is_reproducible_by_seed_whatever_the_order_of_names() -> None:
    arrays = {"a": np.ones((4, 4), dtype=np.float32), "b": np.ones(4, dtype=np.float32)}
    first = AdaptiveParamNoise(seed=9).perturb(arrays, ["a", "b"])
    second = AdaptiveParamNoise(seed=9).perturb(arrays, ("b", "a"))
    other = AdaptiveParamNoise(seed=10).perturb(arrays, ["a", "b"])
    for key in arrays:
        np.testing.assert_array_equal(first[key], second[key])
        assert not np.array_equal(first[key], other[key])
    # Successive calls continue the stream.
    noise = AdaptiveParamNoise(seed=9)
    one, two = noise.perturb(arrays, ["a"]), noise.perturb(arrays, ["a"])
    assert not np.array_equal(one["a"], two["a"])


def test_action_distance_is_rms_and_normalises_env_units() -> None:
    a = np.array([[0.0, 0.0], [1.0, -1.0]])
    b = np.array([[0.5, 0.0], [1.0, 0.0]])
    assert action_distance(a, b) == pytest.approx(math.sqrt((0.25 + 0 + 0 + 1) / 4))
    assert action_distance(a[0], b[0]) == pytest.approx(math.sqrt(0.25 / 2))
    low, high = np.array([-2.0, 0.0]), np.array([2.0, 10.0])
    # env-unit differences scale by 2 / (high - low) = (0.5, 0.2)
    expected = math.sqrt(((0.5 * 0.5) ** 2 + 0 + 0 + (1 * 0.2) ** 2) / 4)
    assert action_distance(a, b, low=low, high=high) == pytest.approx(expected)
    assert action_distance(a, a) == 0.0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"initial_stddev": 0.0}, "initial_stddev"),
        ({"initial_stddev": float("nan")}, "initial_stddev"),
        ({"desired_action_stddev": -0.1}, "desired_action_stddev"),
        ({"adoption_coefficient": 1.0}, "adoption_coefficient"),
        ({"adoption_coefficient": 0.5}, "adoption_coefficient"),
        ({"seed": -1}, "seed"),
        ({"seed": None}, "seed"),
    ],
)
def test_bad_arguments_name_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"seed": 0, **kwargs}
    with pytest.raises(ValueError, match=field):
        AdaptiveParamNoise(**args)


def test_bad_calls_are_refused() -> None:
    noise = AdaptiveParamNoise(seed=0)
    arrays = {"w": np.zeros(3, dtype=np.float32), "i": np.zeros(3, dtype=np.int64)}
    with pytest.raises(ValueError, match=r"unknown array name.*missing.*available: w, i"):
        noise.perturb(arrays, ["missing"])
    with pytest.raises(ValueError, match="floating-point"):
        noise.perturb(arrays, ["i"])
    with pytest.raises(ValueError, match="string"):
        noise.perturb(arrays, "w")
    with pytest.raises(ValueError, match="NaN"):
        noise.perturb({"w": np.array([np.nan], dtype=np.float32)}, ["w"])
    with pytest.raises(ValueError, match="distance"):
        noise.adapt(-1.0)
    with pytest.raises(ValueError, match="distance"):
        noise.adapt(float("inf"))
    with pytest.raises(ValueError, match="same shape"):
        action_distance(np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="together"):
        action_distance(np.zeros(2), np.zeros(2), low=np.zeros(2))
    with pytest.raises(ValueError, match="low < high"):
        action_distance(np.zeros(2), np.zeros(2), low=np.ones(2), high=np.ones(2))
