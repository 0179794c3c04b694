"""Named real-robot wrappers: history observation, continuity penalty, time feature, spec strings."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from steady_actor.envs.build import make_env
from steady_actor.envs.errors import EnvSpecError
from steady_actor.envs.wrappers import (
    WRAPPERS,
    ContinuityPenalty,
    HistoryObservation,
    TimeFeature,
    make_named_wrapper,
    parse_wrapper_spec,
)
from steady_shared.continuity import ContinuityMeter, continuity_cost


class Counter(gym.Env[np.ndarray, np.ndarray]):
    """Tiny deterministic env: obs is (step count, last action[0]), reward 1.0, asymmetric action bounds."""

    observation_space = gym.spaces.Box(
        np.array([0.0, 0.0], dtype=np.float32), np.array([100.0, 4.0], dtype=np.float32), dtype=np.float32
    )
    action_space = gym.spaces.Box(
        np.array([0.0, -1.0], dtype=np.float32), np.array([4.0, 3.0], dtype=np.float32), dtype=np.float32
    )

    def __init__(self) -> None:
        self._t = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._t = 0
        return np.array([0.0, 0.0], dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._t += 1
        a0 = float(np.clip(action[0], 0.0, 4.0))
        return np.array([self._t, a0], dtype=np.float32), 1.0, self._t >= 100, False, {"t": self._t}


def _check(env: gym.Env[Any, Any]) -> None:
    """gymnasium's checker, with its warnings (e.g. an obs outside its space) turned into errors.

    Only two pieces of general advice are let through: checking a wrapped env, and Pendulum's
    (and Counter's) action range not being [-1, 1].
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version")
        warnings.filterwarnings("ignore", message=".*we recommend using a symmetric and normalized space")
        check_env(env, skip_render_check=True)


def _assert_float32_box(space: gym.Space[Any], shape: tuple[int, ...]) -> gym.spaces.Box:
    assert isinstance(space, gym.spaces.Box)
    assert space.dtype == np.float32 and space.shape == shape
    return space


# ---------------------------------------------------------------- history


def test_history_space_bounds_and_values_on_pendulum() -> None:
    base = gym.make("Pendulum-v1")
    env = HistoryObservation(base)
    space = _assert_float32_box(env.observation_space, (3 + 3 + 1,))
    obs_space, act_space = base.observation_space, base.action_space
    assert isinstance(obs_space, gym.spaces.Box) and isinstance(act_space, gym.spaces.Box)
    np.testing.assert_array_equal(space.low, np.concatenate([obs_space.low, obs_space.low, act_space.low]))
    np.testing.assert_array_equal(
        space.high, np.concatenate([obs_space.high, obs_space.high, act_space.high])
    )

    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32
    np.testing.assert_array_equal(obs[:3], obs[3:6])  # prev_obs = obs at reset
    np.testing.assert_array_equal(obs[6:], [0.0])  # midpoint of [-2, 2]
    previous = obs[:3].copy()
    for action in ([1.5], [-0.5], [2.0]):
        obs, *_ = env.step(np.array(action, dtype=np.float32))
        assert obs in space
        np.testing.assert_array_equal(obs[3:6], previous)
        np.testing.assert_array_equal(obs[6:], action)
        previous = obs[:3].copy()
    _check(HistoryObservation(gym.make("Pendulum-v1")))


def test_history_starts_at_the_action_midpoint_and_clips_the_recorded_action() -> None:
    env = HistoryObservation(Counter())
    np.testing.assert_array_equal(env.initial_action, [2.0, 1.0])
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [0, 0, 0, 0, 2.0, 1.0])
    assert obs in env.observation_space
    obs, *_ = env.step(np.array([1.0, 2.0], dtype=np.float32))
    np.testing.assert_array_equal(obs, [1, 1.0, 0, 0, 1.0, 2.0])
    obs, *_ = env.step(np.array([9.0, -5.0], dtype=np.float32))
    np.testing.assert_array_equal(obs, [2, 4.0, 1, 1.0, 4.0, -1.0])
    assert obs in env.observation_space
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, [0, 0, 0, 0, 2.0, 1.0])
    _check(HistoryObservation(Counter()))


# ---------------------------------------------------------------- continuity penalty


def test_penalty_equals_the_continuity_term_for_known_actions() -> None:
    weight = 0.5
    env = ContinuityPenalty(Counter(), weight=weight)
    env.reset(seed=0)
    # action range is (4, 4): normalised steps of the sequence below
    actions = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [4.0, -1.0]], dtype=np.float32)
    expected_terms = [0.0, 100 * (0.5**2 + 0) / 2, 100 * (0 + 0.5**2) / 2, 100 * (0.5**2 + 0.75**2) / 2]
    for action, term in zip(actions, expected_terms, strict=True):
        _, reward, _, _, info = env.step(action)
        assert info["reward_primary"] == 1.0
        assert info["reward_penalty"] == pytest.approx(weight * term, abs=1e-12)
        assert reward == pytest.approx(1.0 - weight * term, abs=1e-12)
        assert info["t"] >= 1  # the env's own info is kept


def test_penalties_sum_to_the_episode_continuity_cost_on_pendulum() -> None:
    env = ContinuityPenalty(gym.make("Pendulum-v1"), weight=2.0)
    low, high = np.array([-2.0]), np.array([2.0])
    rng = np.random.default_rng(0)
    env.reset(seed=1)
    actions, penalties, meter = [], [], ContinuityMeter(low, high)
    for _ in range(200):
        action = rng.uniform(-2, 2, size=1).astype(np.float32)
        _, reward, terminated, truncated, info = env.step(action)
        actions.append(action)
        meter.update(action)
        penalties.append(info["reward_penalty"])
        assert reward == pytest.approx(info["reward_primary"] - info["reward_penalty"], abs=1e-12)
        if terminated or truncated:
            break
    assert truncated and len(actions) == 200
    c = continuity_cost(np.array(actions), low, high)
    assert c == pytest.approx(meter.value, rel=1e-12)
    assert penalties[0] == 0.0
    assert sum(penalties) == pytest.approx(2.0 * (len(actions) - 1) * c, rel=1e-9)
    # A new episode starts without a previous action.
    env.reset()
    _, _, _, _, info = env.step(np.array([2.0], dtype=np.float32))
    assert info["reward_penalty"] == 0.0
    _check(ContinuityPenalty(gym.make("Pendulum-v1"), weight=1.0))


def test_penalty_refuses_bad_actions_before_the_env_moves() -> None:
    env = ContinuityPenalty(Counter(), weight=1.0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.float32))
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["t"] == 1


# ---------------------------------------------------------------- time feature


def test_time_feature_counts_down_from_the_spec_horizon() -> None:
    env = TimeFeature(gym.make("Pendulum-v1"))
    assert env.max_steps == 200
    space = _assert_float32_box(env.observation_space, (4,))
    assert space.low[-1] == 0.0 and space.high[-1] == 1.0
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs[-1] == 1.0
    for t in range(1, 201):
        obs, _, _, truncated, _ = env.step(env.action_space.sample())
        assert obs[-1] == pytest.approx(1 - t / 200)
        assert obs in space
    assert truncated and obs[-1] == 0.0
    obs, _ = env.reset()
    assert obs[-1] == 1.0
    _check(TimeFeature(gym.make("Pendulum-v1")))


def test_time_feature_explicit_horizon_time_limit_clip_and_test_mode() -> None:
    env = TimeFeature(Counter(), max_steps=4)
    env.reset(seed=0)
    feats = [env.step(np.zeros(2, dtype=np.float32))[0][-1] for _ in range(6)]
    np.testing.assert_allclose(feats, [0.75, 0.5, 0.25, 0.0, 0.0, 0.0])
    # a TimeLimit on an env without a spec gives the horizon
    limited = TimeFeature(gym.wrappers.TimeLimit(Counter(), max_episode_steps=10))
    assert limited.max_steps == 10
    # explicit beats the spec
    assert TimeFeature(gym.make("Pendulum-v1"), max_steps=50).max_steps == 50
    frozen = TimeFeature(Counter(), max_steps=4, test_mode=True)
    frozen.reset(seed=0)
    assert all(frozen.step(np.zeros(2, dtype=np.float32))[0][-1] == 1.0 for _ in range(3))
    with pytest.raises(ValueError, match="max_steps"):
        TimeFeature(Counter())
    _check(TimeFeature(Counter(), max_steps=4))


# ---------------------------------------------------------------- spec strings and make_env


@pytest.mark.parametrize(
    ("spec", "name", "values"),
    [
        ("history", "history", {}),
        (" continuity_penalty , weight = 0.1 ", "continuity_penalty", {"weight": 0.1}),
        ("continuity_penalty,weight=1", "continuity_penalty", {"weight": 1}),
        ("time_feature,max_steps=500,test_mode=True", "time_feature", {"max_steps": 500, "test_mode": True}),
        ("time_feature,test_mode=false", "time_feature", {"test_mode": False}),
        ("continuity_penalty,weight=1e-3", "continuity_penalty", {"weight": 1e-3}),
    ],
)
def test_specs_parse_to_typed_values(spec: str, name: str, values: dict[str, Any]) -> None:
    parsed_name, parsed = parse_wrapper_spec(spec)
    assert parsed_name == name and parsed == values
    assert [type(v) for v in parsed.values()] == [type(v) for v in values.values()]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nope", "unknown wrapper 'nope'.*continuity_penalty, history, time_feature"),
        ("", "unknown wrapper ''"),
        ("history,depth=2", "takes no key 'depth'; valid keys: none"),
        ("time_feature,steps=5", "valid keys: max_steps, test_mode"),
        ("continuity_penalty", "needs weight: write continuity_penalty,weight=VALUE"),
        ("continuity_penalty,weight", "expected key=value"),
        ("continuity_penalty,weight=", "expected key=value"),
        ("continuity_penalty,weight=1,", "expected key=value"),
        ("continuity_penalty,weight=high", "not an int, a float or a bool"),
        ("continuity_penalty,weight=1,weight=2", "given twice"),
    ],
)
def test_bad_specs_are_explained(spec: str, message: str) -> None:
    with pytest.raises(EnvSpecError, match=message):
        parse_wrapper_spec(spec)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("continuity_penalty,weight=-1", "weight must be a non-negative"),
        ("continuity_penalty,weight=nan", "weight must be a non-negative"),
        ("continuity_penalty,weight=true", "weight must be a real number"),
        ("time_feature,max_steps=2.5", "max_steps must be a positive integer"),
        ("time_feature,max_steps=0", "max_steps must be a positive integer"),
        ("time_feature,test_mode=1", "test_mode must be a bool"),
    ],
)
def test_bad_values_become_env_spec_errors(spec: str, message: str) -> None:
    with pytest.raises(EnvSpecError, match=message):
        make_named_wrapper(gym.make("Pendulum-v1"), spec)


def test_make_env_applies_named_wrappers_in_order_and_module_paths_still_work() -> None:
    env = make_env(
        "Pendulum-v1",
        wrappers=[
            "continuity_penalty,weight=0.01",
            "history",
            "time_feature",
            "gymnasium.wrappers:RecordEpisodeStatistics",
        ],
    )
    assert isinstance(env, gym.wrappers.RecordEpisodeStatistics)
    time_feature = env.env
    assert isinstance(time_feature, TimeFeature) and time_feature.max_steps == 200
    history = time_feature.env
    assert isinstance(history, HistoryObservation)
    assert isinstance(history.env, ContinuityPenalty) and history.env.weight == 0.01
    _assert_float32_box(env.observation_space, (3 + 3 + 1 + 1,))
    obs, _ = env.reset(seed=0)
    obs, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
    assert obs in env.observation_space
    assert {"reward_primary", "reward_penalty"} <= set(info)
    _check(env)
    with pytest.raises(EnvSpecError, match="unknown wrapper"):
        make_env("Pendulum-v1", wrappers=["no_such_wrapper"])
    with pytest.raises(EnvSpecError, match="cannot import"):
        make_env("Pendulum-v1", wrappers=["no_such_module:Wrapper"])


def test_registry_lists_the_three_wrappers() -> None:
    assert set(WRAPPERS) == {"history", "continuity_penalty", "time_feature"}


def test_wrappers_refuse_unsuitable_spaces() -> None:
    class ImageEnv(Counter):
        observation_space = gym.spaces.Box(0, 1, (2, 2), np.float32)

    with pytest.raises(ValueError, match="1-D Box"):
        HistoryObservation(ImageEnv())
    with pytest.raises(ValueError, match="1-D Box"):
        TimeFeature(ImageEnv(), max_steps=3)
    with pytest.raises(EnvSpecError, match=r"history.*1-D Box"):
        make_named_wrapper(ImageEnv(), "history")


def test_the_checker_used_here_catches_an_observation_outside_its_space() -> None:
    class Broken(HistoryObservation):
        def reset(
            self, *, seed: int | None = None, options: dict[str, Any] | None = None
        ) -> tuple[np.ndarray, dict[str, Any]]:
            obs, info = super().reset(seed=seed, options=options)
            return obs + np.float32(1000.0), info

    with pytest.raises(Exception, match="observation space"):
        _check(Broken(Counter()))
