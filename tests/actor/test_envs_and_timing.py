"""Env loading (gymnasium ids, module:factory robots, wrappers) and the loop's timing arithmetic."""

import time

import gymnasium as gym
import numpy as np
import pytest
from steady_actor.envs import EnvSpecError, make_env
from steady_actor.loop import LoopSettings
from steady_actor.timing import RateKeeper, TickStats


class DiscreteRobot(gym.Env[np.ndarray, int]):
    observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    action_space = gym.spaces.Discrete(3)


def discrete_robot() -> gym.Env[np.ndarray, int]:
    return DiscreteRobot()


def pendulum_factory(g: float = 10.0) -> gym.Env[np.ndarray, np.ndarray]:
    return gym.make("Pendulum-v1", g=g)


def not_an_env() -> object:
    return object()


def test_gymnasium_id_with_kwargs_and_wrappers() -> None:
    env = make_env("Pendulum-v1", kwargs={"g": 9.0}, wrappers=["gymnasium.wrappers:FlattenObservation"])
    assert env.unwrapped.g == 9.0  # type: ignore[attr-defined]
    assert isinstance(env, gym.wrappers.FlattenObservation)


def test_module_factory_is_how_a_robot_plugs_in() -> None:
    env = make_env(f"{__name__}:pendulum_factory", kwargs={"g": 3.0})
    assert env.unwrapped.g == 3.0  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("NoSuchEnv-v0", "cannot make env"),
        ("no_such_module:factory", "cannot import"),
        (f"{__name__}:missing", "no attribute"),
        (f"{__name__}:not_an_env", "not a gymnasium.Env"),
        (f"{__name__}:discrete_robot", "continuous control"),
    ],
)
def test_bad_env_specs_are_explained(spec: str, message: str) -> None:
    with pytest.raises(EnvSpecError, match=message):
        make_env(spec)


def test_bad_loop_settings_name_the_field() -> None:
    with pytest.raises(ValueError, match="swap_at"):
        LoopSettings(swap_at="sometimes")
    with pytest.raises(ValueError, match="control_hz"):
        LoopSettings(control_hz=-1)


def test_unpaced_rate_keeper_never_waits() -> None:
    keeper = RateKeeper(0.0)
    assert keeper.wait() == 0.0 and keeper.wait() == 0.0


def test_rate_keeper_restarts_after_an_overrun_instead_of_bursting() -> None:
    keeper = RateKeeper(1000.0)
    keeper.wait()
    keeper._next = keeper._next - 1.0  # type: ignore[operator]  # pretend the last step took a second
    assert keeper.wait() >= 1.0 - 0.001  # reported as late as it really is
    assert keeper.overruns == 1
    before = time.perf_counter()
    assert keeper.wait() < 0.001  # and the next tick is one period after the restart, not a burst
    assert time.perf_counter() - before >= 0.0009


def test_tick_stats_rate_and_jitter() -> None:
    stats = TickStats(capacity=2)  # grows past its initial capacity
    for k in range(101):
        stats.add(k * 0.01, 0.0005 if k == 50 else 0.0001)
    assert stats.achieved_hz() == pytest.approx(100.0)
    assert stats.jitter_p99_ms() == pytest.approx(0.1, abs=0.05)
    assert np.max(stats.lateness()) == pytest.approx(0.0005)
