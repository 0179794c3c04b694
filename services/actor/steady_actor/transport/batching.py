"""Collecting transitions into preallocated arrays and cutting them into protocol batches."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from steady_shared.protocol.messages import TransitionBatch


class Transition(NamedTuple):
    """One step as recorded: `obs`, the `action` taken, `reward`, `next_obs` and the two done flags."""

    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool
    truncated: bool


class BatchBuilder:
    """Fills fixed-size arrays step by step; `take()` returns a TransitionBatch of what was added."""

    def __init__(
        self,
        run_id: str,
        actor_id: str,
        obs_shape: tuple[int, ...],
        act_shape: tuple[int, ...],
        capacity: int,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"batch size must be >= 1, got {capacity}")
        self.run_id, self.actor_id, self.capacity = run_id, actor_id, capacity
        self._obs = np.empty((capacity, *obs_shape), dtype=np.float32)
        self._next = np.empty((capacity, *obs_shape), dtype=np.float32)
        self._act = np.empty((capacity, *act_shape), dtype=np.float32)
        self._rew = np.empty(capacity, dtype=np.float32)
        self._term = np.empty(capacity, dtype=bool)
        self._trunc = np.empty(capacity, dtype=bool)
        self._intervened = np.zeros(capacity, dtype=bool)
        self.flags_interventions = False
        """Whether batches carry `intervened` (the learner said it takes it); without, an intervened
        step goes as an ordinary one."""
        self._n = 0
        self._policy_version = -1
        self.next_seq = 0

    def __len__(self) -> int:
        return self._n

    @property
    def full(self) -> bool:
        return self._n == self.capacity

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        policy_version: int,
        intervened: bool = False,
    ) -> None:
        """Add one transition (`intervened`: an intervention source chose its action). A batch holds
        one policy version: callers `take()` on a change."""
        i = self._n
        self._obs[i] = obs
        self._act[i] = action
        self._rew[i] = reward
        self._next[i] = next_obs
        self._term[i] = terminated
        self._trunc[i] = truncated
        self._intervened[i] = intervened
        self._policy_version = policy_version
        self._n = i + 1

    @property
    def policy_version(self) -> int:
        return self._policy_version

    def take(self) -> TransitionBatch:
        """The batch of everything added since the last take, with the next sequence number."""
        n = self._n
        flags = self._intervened[:n]
        batch = TransitionBatch(
            run_id=self.run_id,
            actor_id=self.actor_id,
            seq=self.next_seq,
            policy_version=self._policy_version,
            observations=self._obs[:n].copy(),
            actions=self._act[:n].copy(),
            rewards=self._rew[:n].copy(),
            next_observations=self._next[:n].copy(),
            terminated=self._term[:n].copy(),
            truncated=self._trunc[:n].copy(),
            intervened=flags.copy() if self.flags_interventions and flags.any() else None,
        )
        self.next_seq += 1
        self._n = 0
        return batch
