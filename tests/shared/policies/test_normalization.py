"""steady_shared.policies.obs_normalization: SB3 parity of RunningMeanStd and normalize_obs, and the
wire checks.

Reward normalization (learner side) is checked against VecNormalize in
tests/learner/common/test_running_normalization.py.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.running_mean_std import RunningMeanStd as SB3RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from steady_shared.policies.obs_normalization import (
    CLIP,
    EPSILON,
    MEAN,
    VAR,
    ObsNormalizer,
    RunningMeanStd,
    split_normalization,
    to_weights,
)
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.messages import PolicyWeights

OBS_DIM = 4


class _Box(gym.Env[np.ndarray, np.ndarray]):
    observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        return np.zeros(OBS_DIM, np.float32), {}

    def step(self, action: np.ndarray) -> Any:
        return np.zeros(OBS_DIM, np.float32), 0.0, False, False, {}


def _sb3_normalize_obs(
    obs: np.ndarray, mean: np.ndarray, var: np.ndarray, clip: float, epsilon: float
) -> np.ndarray:
    """SB3's own VecNormalize.normalize_obs with these (float64) statistics."""
    venv = VecNormalize(DummyVecEnv([_Box, _Box]), clip_obs=clip, epsilon=epsilon)
    rms = venv.obs_rms
    assert isinstance(rms, SB3RunningMeanStd)
    rms.mean, rms.var = mean, var
    out = venv.normalize_obs(obs)
    assert isinstance(out, np.ndarray)
    return out


def _policy_weights() -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    return (
        {"mu.weight": np.ones((1, OBS_DIM), np.float32), "mu.bias": np.zeros(1, np.float32)},
        {"activation": "tanh", "net_arch": [8]},
    )


def _normalizer(rng: np.random.Generator, clip: float = 10.0, epsilon: float = 1e-8) -> ObsNormalizer:
    mean = rng.normal(0, 3, OBS_DIM).astype(np.float32)
    var = rng.uniform(0, 5, OBS_DIM).astype(np.float32)
    return ObsNormalizer(mean, var, clip, epsilon)


# -- RunningMeanStd ------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(), (3,)])
def test_running_mean_std_equals_sb3_update_by_update(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(0)
    ours, theirs = RunningMeanStd(shape=shape), SB3RunningMeanStd(shape=shape)
    for i in range(60):
        batch = rng.normal(5.0, 10.0 * (i % 4 + 0.1), (int(rng.integers(1, 9)), *shape))
        batch = batch.astype(np.float32 if i % 2 else np.float64)
        ours.update(batch)
        theirs.update(batch)
        np.testing.assert_array_equal(ours.mean, theirs.mean)
        np.testing.assert_array_equal(ours.var, theirs.var)
        assert ours.count == theirs.count
    assert ours.mean.dtype == np.float64 and ours.var.dtype == np.float64
    other = RunningMeanStd(shape=shape)
    other.update(rng.normal(size=(7, *shape)))
    sb3_other = SB3RunningMeanStd(shape=shape)
    sb3_other.mean, sb3_other.var, sb3_other.count = other.mean.copy(), other.var.copy(), other.count
    before = (ours.mean.copy(), ours.var.copy(), ours.count)
    copy = ours.copy()
    copy.combine(other)
    theirs.combine(sb3_other)
    np.testing.assert_array_equal(copy.mean, theirs.mean)
    np.testing.assert_array_equal(copy.var, theirs.var)
    assert copy.count == theirs.count
    np.testing.assert_array_equal(ours.mean, before[0])  # combining the copy left the original alone
    np.testing.assert_array_equal(ours.var, before[1])
    assert ours.count == before[2] and copy.count > ours.count


def test_running_mean_std_starts_as_sb3() -> None:
    ours, theirs = RunningMeanStd(shape=(2,)), SB3RunningMeanStd(shape=(2,))
    np.testing.assert_array_equal(ours.mean, theirs.mean)
    np.testing.assert_array_equal(ours.var, theirs.var)
    assert ours.count == theirs.count == 1e-4


def test_batching_changes_only_rounding() -> None:
    rng = np.random.default_rng(1)
    data = rng.normal(2.0, 3.0, (40, 3))
    one, rows = RunningMeanStd(shape=(3,)), RunningMeanStd(shape=(3,))
    one.update(data)
    for row in data:
        rows.update(row[None])
    np.testing.assert_allclose(one.mean, rows.mean, rtol=1e-12)
    np.testing.assert_allclose(one.var, rows.var, rtol=1e-12)


# -- ObsNormalizer vs VecNormalize.normalize_obs ---------------------------------------------------
@pytest.mark.parametrize(("clip", "epsilon"), [(10.0, 1e-8), (0.5, 1e-8), (5.0, 0.3)])
def test_normalizer_equals_vec_normalize_normalize_obs(clip: float, epsilon: float) -> None:
    rng = np.random.default_rng(2)
    norm = _normalizer(rng, clip, epsilon)
    obs = (rng.normal(0, 20, (50, OBS_DIM))).astype(np.float32)
    # SB3 keeps float64 statistics; ours are their float32 values, exactly representable in float64
    expected = _sb3_normalize_obs(
        obs, norm.mean.astype(np.float64), norm.var.astype(np.float64), clip, epsilon
    )
    got = norm(obs)
    assert got.dtype == np.float32 == expected.dtype
    np.testing.assert_array_equal(got, expected)
    assert np.abs(got).max() == pytest.approx(clip)  # some values clip
    np.testing.assert_array_equal(norm(obs[3]), expected[3])  # one observation


def test_normalizer_with_zero_variance_and_float64_obs() -> None:
    norm = ObsNormalizer(np.ones(OBS_DIM, np.float32), np.zeros(OBS_DIM, np.float32), 10.0, 1e-8)
    obs = np.array([[1.0, 1.0 + 1e-5, 1.0 - 1e-9, 0.0]])
    expected = _sb3_normalize_obs(obs, np.ones(OBS_DIM), np.zeros(OBS_DIM), 10.0, 1e-8)
    np.testing.assert_array_equal(norm(obs), expected)


def test_from_rms_rounds_to_float32_as_the_wire_does() -> None:
    rms = RunningMeanStd(shape=(OBS_DIM,))
    rms.update(np.random.default_rng(3).normal(0.1, 1.0 / 3.0, (9, OBS_DIM)))
    norm = ObsNormalizer.from_rms(rms, 10.0, 1e-8)
    np.testing.assert_array_equal(norm.mean, rms.mean.astype(np.float32))
    np.testing.assert_array_equal(norm.var, rms.var.astype(np.float32))
    assert norm.mean.dtype == np.float32 and not norm.mean.flags.writeable


def test_extreme_but_finite_stats_give_finite_clipped_output() -> None:
    norm = ObsNormalizer(np.full(OBS_DIM, -3e38, np.float32), np.full(OBS_DIM, 3e38, np.float32), 10.0, 1e-8)
    out = norm(np.full((2, OBS_DIM), 3e38, np.float32))
    assert np.isfinite(out).all() and np.abs(out).max() <= 10.0


def test_normalizer_refuses_wrong_observation_shape() -> None:
    norm = _normalizer(np.random.default_rng(4))
    bads: list[Any] = [np.zeros(OBS_DIM + 1), np.zeros((2, 3)), np.zeros((1, 1, OBS_DIM)), np.float32(1.0)]
    for bad in bads:
        with pytest.raises(ValueError, match="observation has shape"):
            norm(bad)


# -- wire: to_weights / split_normalization --------------------------------------------------------
def test_round_trip_through_the_codec() -> None:
    norm = _normalizer(np.random.default_rng(5))
    arrays, config = to_weights(*_policy_weights(), norm)
    assert set(arrays) == {"mu.weight", "mu.bias", MEAN, VAR} and config[CLIP] == 10.0
    msg = PolicyWeights(run_id="r", version=3, num_timesteps=0, n_updates=0, arrays=arrays, config=config)
    got = decode(encode(msg), expect=PolicyWeights)
    back, policy_arrays, policy_config = split_normalization(got.arrays, got.config, obs_dim=OBS_DIM)
    assert back == norm
    p_arrays, p_config = _policy_weights()
    assert policy_config == p_config
    assert set(policy_arrays) == set(p_arrays)
    for k, v in p_arrays.items():
        np.testing.assert_array_equal(policy_arrays[k], v)


def test_no_normalization_keys_mean_none_and_untouched_policy_parts() -> None:
    arrays, config = to_weights(*_policy_weights(), None)
    norm, policy_arrays, policy_config = split_normalization(arrays, config, obs_dim=OBS_DIM)
    assert norm is None and set(policy_arrays) == set(arrays) and policy_config == config


def test_to_weights_refuses_a_policy_that_uses_the_names() -> None:
    arrays, config = _policy_weights()
    norm = _normalizer(np.random.default_rng(6))
    with pytest.raises(ValueError, match=MEAN):
        to_weights({**arrays, MEAN: np.zeros(OBS_DIM, np.float32)}, config, norm)
    with pytest.raises(ValueError, match=CLIP):
        to_weights(arrays, {**config, CLIP: 1.0}, norm)


def _wire(**changes: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    arrays, config = to_weights(*_policy_weights(), _normalizer(np.random.default_rng(7)))
    for key, value in changes.items():
        name = {"mean": MEAN, "var": VAR, "clip": CLIP, "eps": EPSILON}[key]
        target: dict[str, Any] = arrays if key in ("mean", "var") else config
        if value is _DROP:
            del target[name]
        else:
            target[name] = value
    return arrays, config


_DROP = object()
_F32 = np.float32


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"mean": _DROP}, MEAN),
        ({"var": _DROP}, VAR),
        ({"clip": _DROP}, CLIP),
        ({"eps": _DROP}, EPSILON),
        ({"mean": _DROP, "var": _DROP}, MEAN),
        ({"clip": _DROP, "eps": _DROP}, CLIP),
        ({"mean": np.zeros((1, OBS_DIM), _F32)}, MEAN),
        ({"mean": np.zeros(0, _F32), "var": np.zeros(0, _F32)}, MEAN),
        ({"mean": np.zeros(OBS_DIM + 1, _F32)}, VAR),
        ({"var": np.ones(OBS_DIM - 1, _F32)}, VAR),
        ({"mean": np.array([0, np.nan, 0, 0], _F32)}, MEAN),
        ({"var": np.array([1, np.inf, 1, 1], _F32)}, VAR),
        ({"var": np.array([1, -1e-30, 1, 1], _F32)}, VAR),
        ({"mean": np.full(OBS_DIM, 3.5e38)}, MEAN),  # float64 beyond float32's range
        ({"var": np.full(OBS_DIM, -3e38, _F32)}, VAR),
        ({"mean": np.zeros(OBS_DIM, np.int32)}, MEAN),
        ({"mean": [0.0] * OBS_DIM}, MEAN),
        ({"clip": 0.0}, CLIP),
        ({"clip": -1.0}, CLIP),
        ({"clip": math.nan}, CLIP),
        ({"clip": math.inf}, CLIP),
        ({"clip": 3.5e38}, CLIP),  # beyond float32: the float32 result could be infinite
        ({"clip": True}, CLIP),
        ({"clip": "10"}, CLIP),
        ({"eps": 0}, EPSILON),
        ({"eps": -1e-8}, EPSILON),
        ({"eps": math.nan}, EPSILON),
        ({"eps": [1e-8]}, EPSILON),
    ],
)
@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_split_refuses_bad_wire_values_naming_the_field(changes: dict[str, Any], field: str) -> None:
    arrays, config = _wire(**changes)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        split_normalization(arrays, config, obs_dim=OBS_DIM)


def test_split_checks_obs_dim_and_mapping_types() -> None:
    arrays, config = _wire()
    with pytest.raises(ValueError, match="obs_dim 5"):
        split_normalization(arrays, config, obs_dim=OBS_DIM + 1)
    with pytest.raises(ValueError, match="arrays must be a mapping"):
        split_normalization([], config)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="config must be a mapping"):
        split_normalization(arrays, None)  # type: ignore[arg-type]


def test_split_accepts_extreme_finite_values() -> None:
    arrays, config = _wire(
        mean=np.full(OBS_DIM, -3e38, _F32),
        var=np.full(OBS_DIM, 3e38, _F32),
        clip=3e38,
        eps=1,
    )
    norm, _, _ = split_normalization(arrays, config, obs_dim=OBS_DIM)
    assert norm is not None and norm.clip == 3e38 and norm.epsilon == 1.0
    assert np.isfinite(norm(np.full(OBS_DIM, 3e38, _F32))).all()


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_fuzzed_wire_values_either_refused_or_safe() -> None:
    rng = np.random.default_rng(8)
    specials = [0.0, -0.0, 1e-45, -1.0, 3e38, -3e38, 3.5e38, math.nan, math.inf, -math.inf]
    accepted = refused = 0
    for _ in range(300):
        arrays, config = _wire()
        key = str(rng.choice(["mean", "var", "clip", "eps"]))
        if key in ("mean", "var"):
            dim = int(rng.choice([OBS_DIM, OBS_DIM, 0, 1, OBS_DIM + 2]))
            values = rng.normal(0, 1e3, dim)
            if dim:
                values[int(rng.integers(dim))] = rng.choice(specials)
            arrays[MEAN if key == "mean" else VAR] = values.astype(
                np.float32 if rng.random() < 0.5 else np.float64
            )
        else:
            config[CLIP if key == "clip" else EPSILON] = float(rng.choice(specials))
        try:
            norm, _, _ = split_normalization(arrays, config, obs_dim=OBS_DIM)
        except ValueError:
            refused += 1
            continue
        accepted += 1
        assert norm is not None
        out = norm(rng.normal(0, 1e6, (3, OBS_DIM)).astype(np.float32))
        assert out.dtype == np.float32 and np.isfinite(out).all() and (np.abs(out) <= norm.clip).all()
    assert accepted > 20 and refused > 20
