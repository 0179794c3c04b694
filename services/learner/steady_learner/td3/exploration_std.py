"""The paper's TD3 + gSDE learns its exploration std on-policy: once per rollout, one A2C-like step
on the transitions the robots collected with the current weights (stable-baselines3 0.x's
``TD3.train_sde``).

For each actor's run of consecutive rows: discounted returns, bootstrapped with the value function
``vf_net`` where the run stops without a termination (a truncation, the end of what arrived, or a
gap), advantage = return - V(s), and the loss ``-(advantage * log_prob(action)) - sde_ent_coef *
entropy + 0.5 * (return - V(s))^2`` over ``log_std`` and ``vf_net`` (their own Adam, ``lr_sde``; the
log std's gradient clipped to ``sde_max_grad_norm``). ``log_prob`` is that of the action the robot sent
(clipped to the action bounds, in [-1, 1] units) under the current weights' gSDE distribution
(:meth:`GSDETD3Policy.exploration_distribution`). Warm-up rows (random actions, policy version -1)
do not count. Which transitions make a rollout: ``train_freq`` env steps of all actors together, or
``train_freq`` episode ends with ``[n, "episode"]`` (one step for each, oldest first, so as many
steps as SB3 0.x took however the rows arrive); at most :data:`MAX_ROWS` are kept.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch as th
from steady_shared.params.td3 import TD3Params
from torch.nn import functional as F

from steady_learner.td3.policy import GSDETD3Policy

__all__ = ["MAX_ROWS", "ExplorationStd"]

MAX_ROWS = 65_536
"""Rows one update keeps at most (the newest): a bound when training lags far behind."""


_COLUMNS = ("observations", "next_observations", "actions", "rewards", "terminated", "truncated")


class ExplorationStd:
    """Collects the on-policy rows in arrival order and takes the std's step once per rollout."""

    def __init__(self, params: TD3Params) -> None:
        self.params = params
        self.every, self.unit = params.train_every()
        self._pieces: deque[tuple[str, dict[str, np.ndarray]]] = deque()
        self._steps = 0
        self._episodes = 0
        self.updates = 0
        self.metrics: dict[str, float] = {}
        """The latest step's train/sde_* values (policy_loss, value_loss) and train/std."""

    def add(
        self,
        actor: str,
        observations: np.ndarray,
        next_observations: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None:
        """Rows of one batch in [-1, 1] action units (observations as the policy sees them)."""
        values = (observations, next_observations, actions, rewards, terminated, truncated)
        piece = {name: np.asarray(value) for name, value in zip(_COLUMNS, values, strict=True)}
        self._pieces.append((actor, piece))
        self._steps += len(rewards)
        self._episodes += int(np.count_nonzero(np.asarray(terminated) | np.asarray(truncated)))
        while self._steps > MAX_ROWS:  # training far behind: keep the newest rows
            _, oldest = self._pieces.popleft()
            self._steps -= len(oldest["rewards"])

    def due(self) -> bool:
        """A rollout's worth of rows has arrived: train_freq steps, or train_freq episode ends."""
        return (self._episodes if self.unit == "episode" else self._steps) >= self.every

    def clear(self) -> None:
        """Forget the rows collected so far."""
        self._pieces.clear()
        self._steps = self._episodes = 0

    def _rollout(self) -> list[tuple[str, dict[str, np.ndarray]]]:
        """The oldest rollout's rows: the first train_freq steps (a batch split where it ends), or
        everything with episode rollouts."""
        if self.unit == "episode":
            pieces = list(self._pieces)
            self.clear()
            return pieces
        taken: list[tuple[str, dict[str, np.ndarray]]] = []
        need = self.every
        while need > 0 and self._pieces:
            actor, piece = self._pieces.popleft()
            size = len(piece["rewards"])
            if size > need:
                self._pieces.appendleft((actor, {name: column[need:] for name, column in piece.items()}))
                piece = {name: column[:need] for name, column in piece.items()}
                size = need
            taken.append((actor, piece))
            need -= size
            self._steps -= size
        self._episodes = 0
        return taken

    def update(self, policy: GSDETD3Policy, device: th.device) -> bool:
        """One step of the std's objective on the oldest rollout's rows; False without rows."""
        tensors = self._tensors(self._rollout(), policy, device)
        if tensors is None:
            return False
        obs, actions, returns = tensors
        distribution = policy.exploration_distribution(obs)
        log_prob = distribution.log_prob(actions).sum(dim=1)
        values = policy.vf_net(obs).flatten()
        advantage = (returns - values).detach()
        policy_loss = -(advantage * log_prob).mean()
        entropy_loss = -distribution.entropy().sum(dim=1).mean()
        value_loss = F.mse_loss(values, returns)
        loss = policy_loss + self.params.sde_ent_coef * entropy_loss + 0.5 * value_loss
        policy.sde_optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_([policy.log_std], self.params.sde_max_grad_norm)
        policy.sde_optimizer.step()
        self.updates += 1
        self.metrics = {
            "train/sde_policy_loss": float(policy_loss.item()),
            "train/sde_value_loss": float(value_loss.item()),
            "train/std": float(th.exp(policy.log_std).mean().item()),
        }
        return True

    def _tensors(
        self, pieces: list[tuple[str, dict[str, np.ndarray]]], policy: GSDETD3Policy, device: th.device
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor] | None:
        """Observations, actions and bootstrapped discounted returns, each actor's rows in order."""
        by_actor: dict[str, list[dict[str, np.ndarray]]] = {}
        for actor, piece in pieces:
            by_actor.setdefault(actor, []).append(piece)
        outputs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for actor_pieces in by_actor.values():
            rows = {name: np.concatenate([piece[name] for piece in actor_pieces]) for name in _COLUMNS}
            if len(rows["rewards"]):
                outputs.append((rows["observations"], rows["actions"], self._returns(rows, policy, device)))
        if not outputs:
            return None
        obs, actions, returns = (np.concatenate(column) for column in zip(*outputs, strict=True))
        return (
            th.as_tensor(obs, dtype=th.float32, device=device),
            th.as_tensor(np.clip(actions, -1.0, 1.0), dtype=th.float32, device=device),
            th.as_tensor(returns, dtype=th.float32, device=device),
        )

    def _returns(self, rows: dict[str, np.ndarray], policy: GSDETD3Policy, device: th.device) -> np.ndarray:
        """Discounted returns of one actor's consecutive rows, bootstrapped with V(s') wherever the
        trajectory stops without a termination (truncation, the rollout's end, a gap in the rows)."""
        gamma = float(self.params.gamma)
        obs, next_obs = rows["observations"], rows["next_observations"]
        terminated = rows["terminated"].astype(bool)
        truncated = rows["truncated"].astype(bool)
        rewards = rows["rewards"].astype(np.float64)
        with th.no_grad():
            bootstrap = policy.vf_net(th.as_tensor(next_obs, dtype=th.float32, device=device))
        values = bootstrap.flatten().cpu().numpy().astype(np.float64)
        follows = np.zeros(len(rewards), dtype=bool)  # row t+1 continues row t's trajectory
        follows[:-1] = ~(terminated[:-1] | truncated[:-1]) & np.all(next_obs[:-1] == obs[1:], axis=1)
        returns = np.empty(len(rewards), dtype=np.float32)
        later = 0.0
        for t in range(len(rewards) - 1, -1, -1):
            tail = 0.0 if terminated[t] else (later if follows[t] else values[t])
            later = rewards[t] + gamma * tail
            returns[t] = later
        return returns
