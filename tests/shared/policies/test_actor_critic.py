"""Torch-free checks of the numpy actor-critic: config, net_arch reading and hand-computed outputs.

Parity with stable-baselines3 itself is tested in ``tests/learner/on_policy/test_export_actor_critic.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from steady_shared.policies.actor_critic import ActorCriticConfig, ActorCriticPolicy, split_net_arch

LOW = np.array([-1.0, 0.0], np.float32)
HIGH = np.array([1.0, 4.0], np.float32)


def _linear_policy(*, use_sde: bool, squash_output: bool = False) -> ActorCriticPolicy:
    """No hidden layers: h_pi = h_vf = obs (2-D), mu = obs, V = sum(obs) + 0.5."""
    arrays = {
        "mu.weight": np.eye(2, dtype=np.float32),
        "mu.bias": np.zeros(2, np.float32),
        "value.weight": np.ones((1, 2), np.float32),
        "value.bias": np.array([0.5], np.float32),
        "log_std": np.zeros((2, 2) if use_sde else 2, np.float32),
    }
    config = ActorCriticConfig("tanh", [], [], use_sde=use_sde, squash_output=squash_output)
    return ActorCriticPolicy.from_arrays(arrays, config, LOW, HIGH)


def test_config_round_trip_and_validation() -> None:
    config = ActorCriticConfig("tanh", [4], [], use_sde=True, squash_output=True)
    assert ActorCriticConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="squash_output"):
        ActorCriticConfig("tanh", [4], [4], use_sde=False, squash_output=True)
    with pytest.raises(ValueError, match="activation"):
        ActorCriticConfig("sigmoid", [4], [4], use_sde=True)
    with pytest.raises(ValueError, match="vf_arch"):
        ActorCriticConfig("relu", [4], [0], use_sde=True)
    with pytest.raises(ValueError, match="missing key"):
        ActorCriticConfig.from_dict({"activation": "relu"})
    with pytest.raises(ValueError, match="unknown key"):
        ActorCriticConfig.from_dict({**config.to_dict(), "ortho_init": True})


def test_split_net_arch_reads_sb3_forms() -> None:
    assert split_net_arch(None) == ((64, 64), (64, 64))
    assert split_net_arch([8, 4]) == ((8, 4), (8, 4))
    assert split_net_arch({"pi": [8]}) == ((8,), ())
    assert split_net_arch([{"pi": [6], "vf": [2]}]) == ((6,), (2,))
    with pytest.raises(ValueError, match="net_arch dict"):
        split_net_arch({"qf": [4]})
    with pytest.raises(ValueError, match="positive integers"):
        split_net_arch([8, "4"])


def test_gaussian_outputs_by_hand() -> None:
    policy = _linear_policy(use_sde=False)
    obs = np.array([0.3, 5.0], np.float32)
    np.testing.assert_allclose(policy.mean_action(obs), obs)
    np.testing.assert_allclose(policy.value(obs), 5.8, rtol=1e-6)
    # std 1: log N(a; mu, 1) summed over 2 dims; entropy of two unit Gaussians.
    expected = -0.5 * (1.0**2 + 0.0**2) - 2 * math.log(math.sqrt(2 * math.pi))
    np.testing.assert_allclose(policy.log_prob(obs, obs + np.array([1.0, 0.0])), expected, rtol=1e-6)
    entropy = policy.entropy(obs)
    assert entropy is not None
    np.testing.assert_allclose(entropy, 1.0 + math.log(2 * math.pi), rtol=1e-6)
    np.testing.assert_allclose(policy.gaussian_action(obs, np.array([1.0, -2.0])), [1.3, 3.0], rtol=1e-6)
    # predict clips to the bounds; the stored sample stays unclipped.
    np.testing.assert_allclose(policy.predict_deterministic(obs), [0.3, 4.0])


def test_gsde_outputs_by_hand() -> None:
    policy = _linear_policy(use_sde=True)
    obs = np.array([[1.0, 2.0]], np.float32)
    theta = np.array([[0.5, 0.0], [0.0, -1.0]], np.float32)
    np.testing.assert_allclose(policy.sde_action(obs, theta), [[1.5, 0.0]])
    # std_j = sqrt(sum_i obs_i^2 * 1 + 1e-6) = sqrt(5 + 1e-6)
    np.testing.assert_allclose(policy.action_std(obs), [[math.sqrt(5 + 1e-6)] * 2], rtol=1e-6)
    np.testing.assert_allclose(policy.env_action(np.array([1.5, -3.0])), [1.0, 0.0])


def test_squashed_gsde_rescales_and_corrects_log_prob() -> None:
    policy = _linear_policy(use_sde=True, squash_output=True)
    obs = np.array([0.2, -0.4], np.float32)
    np.testing.assert_allclose(policy.mean_action(obs), np.tanh(obs), rtol=1e-6)
    np.testing.assert_allclose(policy.env_action(np.array([0.0, 0.5])), [0.0, 3.0])
    assert policy.entropy(obs) is None
    a = np.tanh(obs)  # the mode: the Gaussian term is at its peak
    std = math.sqrt(0.2**2 + 0.4**2 + 1e-6)
    expected = -2 * (math.log(std) + math.log(math.sqrt(2 * math.pi)))
    expected -= sum(math.log(1 - math.tanh(x) ** 2 + 1e-6) for x in (0.2, -0.4))
    np.testing.assert_allclose(policy.log_prob(obs, a), expected, rtol=1e-5)


def test_bad_inputs_are_refused_by_name() -> None:
    policy = _linear_policy(use_sde=True)
    with pytest.raises(ValueError, match="observation contains NaN"):
        policy.value(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match="exploration matrix contains NaN"):
        policy.sde_action(np.zeros(2, np.float32), np.full((2, 2), np.inf, np.float32))
    with pytest.raises(ValueError, match="action_low must be strictly below"):
        ActorCriticPolicy.from_arrays(dict(policy.arrays), policy.config, HIGH, LOW)
    with pytest.raises(ValueError, match="unexpected actor-critic array"):
        ActorCriticPolicy.from_arrays(
            {**policy.arrays, "pi.0.weight": np.zeros((2, 2))}, policy.config, LOW, HIGH
        )
    with pytest.raises(ValueError, match="sigma exists only"):
        _ = _linear_policy(use_sde=False).sigma
