"""The demonstration buffer of a SAC or TD3 run: the demonstrations it was given (``--demos``) and the
transitions a human (or a script) commanded during the run, kept apart and sampled at a stated share
of every minibatch, as HIL-SERL and RLPD do.

Demonstrations and intervened transitions go into the replay buffer like any other; with
``demo_ratio`` r > 0 they are also appended (`replay_buffer.extend`) to `MixedReplayBuffer.demos`,
which the replay buffer's ring never overwrites, and each ``sample(batch_size)`` of ``SAC.train`` /
``TD3.train`` draws ``round(r * batch_size)`` of its rows there (uniformly) and the rest from the
replay buffer, once the demonstration buffer holds anything. The two buffers are one pickled object,
so the checkpoint keeps both.
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples


class MixedReplayBuffer(ReplayBuffer):
    """SB3's replay buffer, with a demonstration buffer sampled at ``demo_ratio``."""

    demos: ReplayBuffer
    demo_ratio: float

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:
        """``round(ratio * batch_size)`` rows from the demonstration buffer (none while it is empty),
        the rest from the replay buffer (in that order: replay rows first)."""
        from_demos = round(self.demo_ratio * batch_size) if self.demos.size() > 0 else 0
        if from_demos == 0:
            return super().sample(batch_size, env=env)
        if from_demos >= batch_size or self.size() == 0:
            return self.demos.sample(batch_size, env=env)
        replay = super().sample(batch_size - from_demos, env=env)
        extra = self.demos.sample(from_demos, env=env)
        joined: list[Any] = [
            None if a is None or b is None else th.cat((a, b)) for a, b in zip(replay, extra, strict=True)
        ]
        return ReplayBufferSamples(*joined)


def with_demos(buffer: ReplayBuffer, ratio: float) -> MixedReplayBuffer:
    """`buffer` (its arrays as they are, nothing copied) as a `MixedReplayBuffer` sampling its
    demonstration buffer at `ratio`; one that already is keeps its demonstration buffer, with the new
    ratio (a run restarted with another one)."""
    if not 0.0 <= ratio <= 1.0:
        raise ValueError(f"demo_ratio must be in [0, 1], got {ratio}")
    if isinstance(buffer, MixedReplayBuffer):
        buffer.demo_ratio = ratio
        return buffer
    mixed = MixedReplayBuffer.__new__(MixedReplayBuffer)
    mixed.__dict__.update(buffer.__dict__)
    mixed.demos = ReplayBuffer(
        buffer.buffer_size,
        buffer.observation_space,
        buffer.action_space,
        device=buffer.device,
        n_envs=1,
        handle_timeout_termination=buffer.handle_timeout_termination,
    )
    mixed.demo_ratio = ratio
    return mixed
