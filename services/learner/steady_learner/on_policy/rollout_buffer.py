"""SB3's RolloutBuffer for one on-policy round, filled as ``OnPolicyAlgorithm.collect_rollouts`` fills it.

Column ``k`` is fragment ``k`` (one worker), row ``t`` its step ``t``. With the policy that chose the
actions (weights version v, nothing trained since it was published) this stores what SB3 would have:

- observations and actions as sent (actions are the unclipped samples of the distribution);
- ``values`` and ``log_probs`` recomputed: ``policy.evaluate_actions(obs, actions)`` (they depend on
  the observation, the action and the weights, not on the worker's exploration matrix);
- ``episode_starts[0]`` the fragment's flag, ``episode_starts[t] = done[t-1]`` after it;
- time-limit bootstrap: ``rewards[t] += gamma * V(next_obs[t])`` where truncated and not terminated
  (``next_obs`` is then the terminal observation, as SB3's ``infos["terminal_observation"]``);
- ``compute_returns_and_advantage(V(next_obs[-1]), done[-1])``;
- intervened steps stay in the returns and advantages and are left out of the losses
  (`policy_steps.py`).

With ``normalize``, `normalize_round` first normalizes the round's observations with the frozen
statistics of v (those its workers acted on) and its rewards with the running return statistics, then
updates the observation statistics with the round's raw observations and freezes them for v+1
(docs/architecture.md, "Normalization").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch as th
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from steady_learner.common.running_normalization import RunningNormalization
from steady_learner.on_policy.fragments import Fragment
from steady_learner.on_policy.policy_steps import keep_policy_steps

__all__ = ["RoundArrays", "fill_rollout_buffer", "normalize_round", "normalized", "stack_round"]


@dataclass(frozen=True, eq=False)
class RoundArrays:
    """One round as time-major arrays: ``[n_steps, K, ...]`` (K fragments, one column each)."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode_start: np.ndarray
    """``[K]`` bool: whether each fragment's first step starts an episode."""
    intervened: np.ndarray
    """``[n_steps, K]`` bool: steps an intervention source commanded (left out of the losses)."""

    @property
    def dones(self) -> np.ndarray:
        return self.terminated | self.truncated

    @property
    def n_steps(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def n_envs(self) -> int:
        return int(self.rewards.shape[1])


def stack_round(fragments: Sequence[Fragment]) -> RoundArrays:
    """Stack equally long fragments side by side (column order = the given order)."""
    if not fragments:
        raise ValueError("a round needs at least one fragment")
    sizes = {f.size for f in fragments}
    if len(sizes) != 1:
        raise ValueError(f"fragments of one round must be equally long, got sizes {sorted(sizes)}")

    def column(name: str) -> np.ndarray:
        return np.stack([getattr(f, name) for f in fragments], axis=1)

    return RoundArrays(
        observations=column("observations").astype(np.float32, copy=False),
        actions=column("actions").astype(np.float32, copy=False),
        rewards=column("rewards").astype(np.float32, copy=False),
        next_observations=column("next_observations").astype(np.float32, copy=False),
        terminated=column("terminated").astype(bool, copy=False),
        truncated=column("truncated").astype(bool, copy=False),
        episode_start=np.array([f.episode_start for f in fragments], dtype=bool),
        intervened=column("intervened").astype(bool, copy=False),
    )


def normalized(
    arrays: RoundArrays,
    *,
    obs: Callable[[np.ndarray], np.ndarray] | None = None,
    rewards: np.ndarray | None = None,
) -> RoundArrays:
    """`arrays` with observations (and next observations) passed through ``obs`` (a frozen
    normalizer taking ``[batch, obs_dim]``) and the rewards replaced by ``rewards`` (``[n_steps, K]``,
    already normalized); each left as it is when None."""
    changes: dict[str, np.ndarray] = {}
    if obs is not None:
        n, k = arrays.n_steps, arrays.n_envs
        for name in ("observations", "next_observations"):
            rows = getattr(arrays, name).reshape(n * k, -1)
            changes[name] = np.asarray(obs(rows), dtype=np.float32).reshape(getattr(arrays, name).shape)
    if rewards is not None:
        if rewards.shape != arrays.rewards.shape:
            raise ValueError(
                f"normalized rewards have shape {rewards.shape}, expected {arrays.rewards.shape}"
            )
        changes["rewards"] = rewards.astype(np.float32, copy=False)
    return replace(arrays, **changes)


def normalize_round(
    arrays: RoundArrays, worker_ids: Sequence[str], normalization: RunningNormalization
) -> RoundArrays:
    """Round v normalized for training (observations with the statistics frozen for v, rewards step by
    step in VecNormalize's order, column k belonging to ``worker_ids[k]``); afterwards the statistics
    take the round's raw observations and are frozen for v+1."""
    rewards = normalization.normalize_round_rewards(worker_ids, arrays.rewards, arrays.dones)
    obs = normalization.normalize_obs_frozen if normalization.norm_obs else None
    out = normalized(arrays, obs=obs, rewards=rewards)
    normalization.update_obs_round(arrays.observations)
    normalization.freeze()
    return out


def fill_rollout_buffer(model: OnPolicyAlgorithm, arrays: RoundArrays) -> RolloutBuffer:
    """A new RolloutBuffer (``buffer_size = n_steps``, ``n_envs = K``) holding `arrays`, with values,
    log-probabilities, returns and advantages computed by ``model.policy`` (see the module docstring)."""
    policy = model.policy
    n, k = arrays.n_steps, arrays.n_envs
    buffer_class = model.rollout_buffer_class or RolloutBuffer
    buffer = buffer_class(
        n,
        model.observation_space,
        model.action_space,
        device=model.device,
        gamma=model.gamma,
        gae_lambda=model.gae_lambda,
        n_envs=k,
        **model.rollout_buffer_kwargs,
    )
    obs_shape = arrays.observations.shape[2:]
    policy.set_training_mode(False)
    with th.no_grad():
        obs = th.as_tensor(arrays.observations.reshape(n * k, *obs_shape), device=model.device)
        actions = th.as_tensor(arrays.actions.reshape(n * k, -1), device=model.device)
        values, log_probs, _ = policy.evaluate_actions(obs, actions)
        next_values = policy.predict_values(
            th.as_tensor(arrays.next_observations.reshape(n * k, *obs_shape), device=model.device)
        )
    values_nk = values.cpu().numpy().reshape(n, k).astype(np.float32)
    next_nk = next_values.cpu().numpy().reshape(n, k).astype(np.float32)

    rewards = arrays.rewards.astype(np.float32, copy=True)
    timeout = arrays.truncated & ~arrays.terminated
    # SB3: rewards[idx] += gamma * terminal_value, the product taken in float32 by torch
    bootstrap = (np.float32(model.gamma) * next_nk).astype(np.float32)
    rewards[timeout] += bootstrap[timeout]

    episode_starts = np.empty((n, k), dtype=np.float32)
    episode_starts[0] = arrays.episode_start
    episode_starts[1:] = arrays.dones[:-1]

    buffer.observations[:] = arrays.observations.reshape(buffer.observations.shape)
    buffer.actions[:] = arrays.actions.reshape(buffer.actions.shape)
    buffer.rewards[:] = rewards
    buffer.episode_starts[:] = episode_starts
    buffer.values[:] = values_nk
    buffer.log_probs[:] = log_probs.cpu().numpy().reshape(n, k)
    buffer.pos = n
    buffer.full = True
    last_values = th.as_tensor(next_nk[-1], device=model.device)
    buffer.compute_returns_and_advantage(last_values=last_values, dones=arrays.dones[-1])
    return keep_policy_steps(buffer, arrays.intervened)
