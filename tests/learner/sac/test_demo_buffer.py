"""The demonstration buffer: each minibatch holds the stated share of intervened transitions once any
exist, the replay buffer keeps every transition, and a pickle (the checkpoint) keeps both."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.buffers import ReplayBuffer
from steady_learner.sac.demo_buffer import MixedReplayBuffer, with_demos
from steady_learner.sac.replay_buffer import extend

OBS = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)


def rows(first: float, n: int) -> tuple[np.ndarray, ...]:
    """n transitions whose observations are first, first + 1, ... (so a sample says where it came from)."""
    obs = np.repeat(np.arange(first, first + n, dtype=np.float32)[:, None], 2, axis=1)
    return (
        obs,
        obs + 0.5,
        np.zeros((n, 1), np.float32),
        np.ones(n, np.float32),
        np.zeros(n, bool),
        np.zeros(n, bool),
    )


@pytest.mark.parametrize(("ratio", "expected"), [(0.5, 16), (0.25, 8), (1.0, 32), (0.0, 0)])
def test_each_minibatch_holds_the_stated_share(ratio: float, expected: int) -> None:
    buffer = with_demos(ReplayBuffer(1000, OBS, ACT), ratio)
    assert isinstance(buffer, MixedReplayBuffer)
    extend(buffer, *rows(0, 200))
    assert (buffer.sample(32).observations[:, 0] < 200).all()  # nothing intervened yet: replay only
    extend(buffer.demos, *rows(1000, 10))
    for _ in range(20):
        sample = buffer.sample(32)
        assert sample.observations.shape == (32, 2) and sample.rewards.shape == (32, 1)
        from_demos = int((sample.observations[:, 0] >= 1000).sum())
        assert from_demos == expected
        np.testing.assert_array_equal(sample.next_observations.numpy(), sample.observations.numpy() + 0.5)


def test_the_pickle_keeps_both_buffers_and_a_new_ratio_keeps_the_interventions() -> None:
    buffer = with_demos(ReplayBuffer(100, OBS, ACT), 0.5)
    extend(buffer, *rows(0, 30))
    extend(buffer.demos, *rows(1000, 7))
    back = pickle.loads(pickle.dumps(buffer))
    assert back.size() == 30 and back.demos.size() == 7 and back.demo_ratio == 0.5
    again = with_demos(back, 0.0)
    assert again is back and again.demo_ratio == 0.0 and again.demos.size() == 7
    assert (again.sample(64).observations[:, 0] < 1000).all()
    with pytest.raises(ValueError, match="demo_ratio"):
        with_demos(back, 1.5)


def test_wrapping_copies_nothing() -> None:
    plain = ReplayBuffer(50, OBS, ACT)
    extend(plain, *rows(0, 5))
    mixed = with_demos(plain, 0.5)
    assert mixed.observations is plain.observations and mixed.size() == 5 and mixed.pos == plain.pos
