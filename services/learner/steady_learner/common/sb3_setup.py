"""The bookkeeping SB3's `learn()` would set on a model: the learner drives `train()` itself."""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.logger import configure


def prepare_model(model: BaseAlgorithm, total_timesteps: int, run_dir: Path) -> None:
    """Set the budget, start time, episode-info buffers and the CSV + TensorBoard logger in
    `run_dir/logs`, as `learn()` does before its first rollout."""
    model._total_timesteps = total_timesteps
    model.start_time = time.time_ns()
    model._num_timesteps_at_start = model.num_timesteps
    model.ep_info_buffer = deque(maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(maxlen=model._stats_window_size)
    model.set_logger(configure(str(run_dir / "logs"), ["csv", "tensorboard"]))
