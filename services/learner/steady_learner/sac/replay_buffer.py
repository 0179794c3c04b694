"""Writing received transitions into SB3's own replay buffer, a whole batch at a time.

`ReplayBuffer.add` takes one step of n_envs transitions; calling it per transition costs more Python
time than the learner can spare at tens of thousands of transitions per second. `extend` writes a batch
with numpy slices, exactly as repeated `add` calls would (the test compares the two), including the
wrap-around of the ring and SB3's timeout handling: `dones` is terminated OR truncated and `timeouts`
is truncated-and-not-terminated, so `dones * (1 - timeouts)` in `sample()` bootstraps through time
limits but not through real terminations.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer


def scale_actions(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Env-unit actions to SB3's [-1, 1] buffer actions (the inverse of `unscale_action`)."""
    return (2.0 * ((actions - low) / (high - low)) - 1.0).astype(np.float32)


def extend(
    buffer: ReplayBuffer,
    observations: np.ndarray,
    next_observations: np.ndarray,
    buffer_actions: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
) -> None:
    """Append n transitions (leading dimension n) to an n_envs=1 ReplayBuffer."""
    if buffer.n_envs != 1:
        raise ValueError("Steady's learner keeps a replay buffer with n_envs=1")
    if buffer.optimize_memory_usage:
        raise ValueError("optimize_memory_usage is not supported: transitions from actors interleave")
    n = len(observations)
    size = buffer.buffer_size
    if n > size:  # only the newest `size` transitions survive, as with repeated add()
        skip = n - size
        buffer.pos = (buffer.pos + skip) % size
        buffer.full = True
        observations, next_observations = observations[skip:], next_observations[skip:]
        buffer_actions, rewards = buffer_actions[skip:], rewards[skip:]
        terminated, truncated = terminated[skip:], truncated[skip:]
        n = size
    dones = np.logical_or(terminated, truncated)
    timeouts = np.logical_and(truncated, np.logical_not(terminated))
    start = buffer.pos
    first = min(n, size - start)
    for dst, src in ((slice(start, start + first), slice(0, first)), (slice(0, n - first), slice(first, n))):
        if src.stop <= src.start:
            continue
        buffer.observations[dst, 0] = observations[src].reshape((-1, *buffer.obs_shape))
        buffer.next_observations[dst, 0] = next_observations[src].reshape((-1, *buffer.obs_shape))
        buffer.actions[dst, 0] = buffer_actions[src].reshape((-1, buffer.action_dim))
        buffer.rewards[dst, 0] = rewards[src]
        buffer.dones[dst, 0] = dones[src]
        if buffer.handle_timeout_termination:
            buffer.timeouts[dst, 0] = timeouts[src]
    end = start + n
    if end >= size:
        buffer.full = True
    buffer.pos = end % size
