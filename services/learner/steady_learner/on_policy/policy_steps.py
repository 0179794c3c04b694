"""PPO / A2C and intervened steps: the policy gradient is trained on the policy's own actions only.

An intervened step's action came from a person (or a script), not from the policy whose weights
collected the round, so its probability ratio and policy-gradient term are not those of an on-policy
sample; its value target is one of a return the policy did not earn alone either. Steady keeps the
step in the trajectory, where it belongs (its reward and the bootstrap through it enter the returns
and advantages of the policy steps before it, computed over the whole round as SB3 does), and leaves
it out of every loss: `keep_policy_steps` makes the round's rollout buffer yield policy steps only,
in SB3's own minibatches. A round with no policy step trains nothing (`policy_steps` says so).
"""

from __future__ import annotations

from collections.abc import Generator

import numpy as np
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.type_aliases import RolloutBufferSamples

_TENSORS = ("observations", "actions", "values", "log_probs", "advantages", "returns")
"""What `RolloutBuffer.get` flattens (SB3 2.x)."""


class PolicyStepsRolloutBuffer(RolloutBuffer):
    """A `RolloutBuffer` whose `get` yields the rows `keep` marks only (flattened like SB3's arrays:
    row ``env * buffer_size + t``)."""

    keep: np.ndarray

    def get(self, batch_size: int | None = None) -> Generator[RolloutBufferSamples, None, None]:
        assert self.full, ""
        indices = np.random.permutation(np.flatnonzero(self.keep))
        if not self.generator_ready:
            for tensor in _TENSORS:
                self.__dict__[tensor] = self.swap_and_flatten(self.__dict__[tensor])
            self.generator_ready = True
        size = len(indices) if batch_size is None else batch_size
        for start in range(0, len(indices), max(size, 1)):
            yield self._get_samples(indices[start : start + size])


def keep_policy_steps(buffer: RolloutBuffer, intervened: np.ndarray) -> RolloutBuffer:
    """`buffer` (filled, ``[n_steps, n_envs]``) yielding only the steps not `intervened`
    (``[n_steps, n_envs]`` bool); unchanged when none is. ValueError for a buffer class other than
    SB3's `RolloutBuffer`, whose sampling this cannot narrow."""
    if not intervened.any():
        return buffer
    if type(buffer) is not RolloutBuffer:
        raise ValueError(
            f"intervened steps cannot be left out of a {type(buffer).__name__} (only SB3's RolloutBuffer)"
        )
    buffer.__class__ = PolicyStepsRolloutBuffer
    assert isinstance(buffer, PolicyStepsRolloutBuffer)
    buffer.keep = ~np.asarray(intervened, dtype=bool).T.reshape(-1)
    return buffer


def policy_steps(buffer: RolloutBuffer) -> int:
    """How many rows `buffer.get` yields."""
    if isinstance(buffer, PolicyStepsRolloutBuffer):
        return int(np.count_nonzero(buffer.keep))
    return buffer.buffer_size * buffer.n_envs
