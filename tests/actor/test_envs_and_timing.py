"""Env loading (gymnasium ids, module:factory robots, wrappers) and the loop's timing arithmetic."""

import time
import tracemalloc

import gymnasium as gym
import numpy as np
import pytest
from steady_actor.control.sac_loop import LoopSettings
from steady_actor.control.timing import RateKeeper, TickStats
from steady_actor.envs.build import make_env
from steady_actor.envs.errors import EnvSpecError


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
    with pytest.raises(ValueError, match="barrier must be one of hold, discard"):
        LoopSettings(barrier="spin")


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
    assert keeper.wait() < 0.1  # and the next tick is one period after the restart, not a burst (0.1: load)
    assert time.perf_counter() - before >= 0.0009


def test_tick_stats_rate_and_jitter() -> None:
    stats = TickStats()
    for k in range(101):
        stats.add(k * 0.01, 0.0005 if k == 50 else 0.0001)
    assert stats.achieved_hz() == pytest.approx(100.0)
    assert stats.jitter_p99_ms() == pytest.approx(0.1, rel=TickStats.RELATIVE_ERROR)
    assert stats.max_lateness_s() == pytest.approx(0.0005)
    stats.reset()
    assert stats.count == 0 and stats.jitter_p99_ms() == 0.0 and stats.achieved_hz() == 0.0


def test_tick_stats_memory_stays_fixed_and_percentiles_stay_accurate() -> None:
    # a million ticks (~17 min at 1 kHz) without sleeping: the old arrays grew by 16 bytes per tick
    n = 1_000_000
    rng = np.random.default_rng(0)
    late = np.concatenate([rng.lognormal(np.log(50e-6), 1.0, n - 10), np.full(10, 0.2)])
    rng.shuffle(late)
    late[::7] *= -1  # early ticks count by their magnitude
    values = late.tolist()
    stats = TickStats()
    add = stats.add
    traced = n - 100_000
    for k in range(traced):
        add(k * 0.001, values[k])
    tracemalloc.start()  # the last 100k ticks are traced (tracing all would take seconds)
    before = tracemalloc.get_traced_memory()[0]
    for k in range(traced, n):
        add(k * 0.001, values[k])
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert grown < 32 * 1024  # fixed memory (a few counters growing past small ints); it was 1.6 MB
    exact = np.abs(late)
    for q in (50, 90, 99, 99.9):
        assert stats.lateness_percentile_s(q) == pytest.approx(
            np.percentile(exact, q, method="inverted_cdf"), rel=TickStats.RELATIVE_ERROR
        ), q
    assert stats.max_lateness_s() == pytest.approx(0.2)
    assert stats.count == n and stats.achieved_hz() == pytest.approx(1000.0)
