"""A gymnasium env whose steps take real time, standing in for a robot in the wall-clock benchmark.

`RealTimeStep` wraps an env so that every `step()` returns one control period after it was called
(the command is applied, the world moves for a period, the sensors are read); the simulated step's
own compute time is inside that period. Time a caller spends between steps (an SB3 `train()` call,
say) is not absorbed: it adds on top, as it would on a robot that holds its last command while the
learner trains. `make` is the `module:factory` an actor takes (`--env realtime_env:make` with
bench/ on PYTHONPATH).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np


class RealTimeStep(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Each step lasts `1 / hz` seconds of wall time (sleep, then a short spin for the last 0.3 ms)."""

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray], hz: float) -> None:
        super().__init__(env)
        if hz <= 0:
            raise ValueError(f"hz must be > 0, got {hz}")
        self.period = 1.0 / hz

    def step(self, action: np.ndarray) -> Any:
        deadline = time.perf_counter() + self.period
        result = self.env.step(action)
        remaining = deadline - time.perf_counter() - 0.0003
        if remaining > 0:
            time.sleep(remaining)
        while time.perf_counter() < deadline:
            pass
        return result


def make(env_id: str = "Pendulum-v1", hz: float = 30.0) -> gym.Env[np.ndarray, np.ndarray]:
    """`gym.make(env_id)` wrapped in RealTimeStep at `hz`."""
    return RealTimeStep(gym.make(env_id), hz)
