"""`extend` must leave SB3's ReplayBuffer exactly as repeated `add` calls would."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.buffers import ReplayBuffer
from steady_learner.sac.replay_buffer import extend, scale_actions

OBS = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
ACT = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)


def _buffers(size: int) -> tuple[ReplayBuffer, ReplayBuffer]:
    return (
        ReplayBuffer(size, OBS, ACT, handle_timeout_termination=True),
        ReplayBuffer(size, OBS, ACT, handle_timeout_termination=True),
    )


def _batch(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    return {
        "observations": rng.normal(size=(n, 3)).astype(np.float32),
        "next_observations": rng.normal(size=(n, 3)).astype(np.float32),
        "buffer_actions": rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminated": rng.random(n) < 0.2,
        "truncated": rng.random(n) < 0.2,
    }


def _add_one_by_one(buffer: ReplayBuffer, batch: dict[str, np.ndarray]) -> None:
    for i in range(len(batch["rewards"])):
        terminated, truncated = bool(batch["terminated"][i]), bool(batch["truncated"][i])
        buffer.add(
            batch["observations"][i : i + 1],
            batch["next_observations"][i : i + 1],
            batch["buffer_actions"][i : i + 1],
            batch["rewards"][i : i + 1],
            np.array([terminated or truncated]),
            [{"TimeLimit.truncated": truncated and not terminated}],
        )


@pytest.mark.parametrize("sizes", [[5], [3, 4, 2], [7, 7, 7, 7], [25], [1] * 12])
def test_extend_matches_repeated_add_including_wraparound(sizes: list[int]) -> None:
    rng = np.random.default_rng(0)
    fast, slow = _buffers(10)
    for n in sizes:
        batch = _batch(rng, n)
        extend(fast, **batch)
        _add_one_by_one(slow, batch)
        assert (fast.pos, fast.full) == (slow.pos, slow.full)
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)


def test_timeouts_bootstrap_but_terminations_do_not() -> None:
    fast, _ = _buffers(4)
    batch = _batch(np.random.default_rng(1), 3)
    batch["terminated"] = np.array([True, False, True])
    batch["truncated"] = np.array([False, True, True])
    extend(fast, **batch)
    effective_done = fast.dones[:3, 0] * (1 - fast.timeouts[:3, 0])
    np.testing.assert_array_equal(effective_done, [1.0, 0.0, 1.0])


def test_scale_actions_inverts_sb3_unscale() -> None:
    low, high = np.array([-2.0, 0.0], np.float32), np.array([1.0, 4.0], np.float32)
    scaled = np.array([[-1.0, 1.0], [0.0, 0.5]], np.float32)
    env_units = low + 0.5 * (scaled + 1.0) * (high - low)
    np.testing.assert_allclose(scale_actions(env_units, low, high), scaled, atol=1e-6)
