"""A PPO / A2C update that fails safe: after `model.train()` the losses SB3 logged and every policy
parameter must be finite, else the policy and its optimizer are put back as they were before it.

Unlike SAC's `guard.TrainingGuard` (one snapshot per publish, many chunks), an on-policy round is one
`train()` call, so the snapshot is taken right before it: the state restored is the one the workers
collected the round with (weights version v), and the next version republishes it.
"""

from __future__ import annotations

import logging
import math

import torch
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from steady_shared.ratelog import RateLimitedLog

from steady_learner.common.torch_state import clone_state

log = logging.getLogger(__name__)

LOSSES = (
    "train/loss",
    "train/policy_gradient_loss",
    "train/policy_loss",
    "train/value_loss",
    "train/entropy_loss",
    "train/approx_kl",
)
"""Values SB3's PPO.train() / A2C.train() record that must be finite (those it records)."""


class OnPolicyGuard:
    """Runs `model.train()` and rolls it back when it produced non-finite values (or torch raised)."""

    def __init__(self, model: OnPolicyAlgorithm) -> None:
        self.model = model
        self.rollbacks = 0
        """Rounds whose update was thrown away."""
        self._log = RateLimitedLog(log, burst=3, interval_s=30.0)

    def train(self) -> bool:
        """One `model.train()`; False (and the previous state back) if it was not finite."""
        model = self.model
        saved_policy = clone_state(model.policy.state_dict())
        saved_optimizer = clone_state(model.policy.optimizer.state_dict())
        saved_updates = model._n_updates
        try:
            model.train()
            problem = self._problem()
        except (ValueError, RuntimeError) as error:  # torch distributions refuse NaN parameters
            problem = f"train() raised {type(error).__name__}: {error}"
        if problem is None:
            return True
        model.policy.load_state_dict(saved_policy)
        model.policy.optimizer.load_state_dict(saved_optimizer)
        model._n_updates = saved_updates
        self.rollbacks += 1
        self._log.warning("rollback", f"update of this round discarded ({problem}); the policy is unchanged")
        return False

    def _problem(self) -> str | None:
        values = self.model.logger.name_to_value
        for name in LOSSES:
            value = values.get(name)
            if value is not None and not math.isfinite(float(value)):
                return f"{name} = {value}"
        named = list(self.model.policy.named_parameters())
        with torch.no_grad():  # one test over every parameter; which one, only when it fails
            if bool(torch.isfinite(torch.cat([p.reshape(-1) for _, p in named])).all()):
                return None
        for name, parameter in named:
            if not torch.isfinite(parameter).all():
                return f"parameter {name} is not finite"
        return None
