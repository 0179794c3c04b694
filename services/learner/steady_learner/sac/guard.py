"""A training step that fails safe: whatever the replay buffer holds, the model stays finite.

`TrainingGuard.train()` runs one chunk of SB3's `SAC.train()` and then checks that the losses SB3
logged and every parameter (actor, critics, target critics, log of the entropy coefficient) are finite.
If they are not, or torch raised on the way (a NaN reaching a `Normal` distribution raises
`ValueError`), it puts back the last good state: the policy's parameters, both optimizers' state and
the entropy coefficient with its optimizer, as they were when `snapshot()` last ran. The learner takes
a snapshot right after each weights publish (so the state it restores is one the actors already have),
which costs a copy of the parameters and the Adam moments: measured in docs/benchmarks.md.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import torch
from stable_baselines3 import SAC, TD3
from steady_shared.ratelog import RateLimitedLog

from steady_learner.common.torch_state import clone_state

log = logging.getLogger(__name__)

LOSSES = ("train/actor_loss", "train/critic_loss", "train/ent_coef_loss", "train/ent_coef")
"""Values SB3's SAC.train() records that must be finite after a chunk."""


class TrainingGuard:
    """Keeps the last good training state of one SAC (or TD3) model and restores it after a bad chunk."""

    def __init__(self, model: SAC | TD3) -> None:
        self.model = model
        self.bad_chunks = 0
        """train() chunks whose result was thrown away (non-finite values, or torch raised)."""
        self.bad_updates = 0
        """Gradient steps in those chunks."""
        self._saved: dict[str, Any] = {}
        self._log = RateLimitedLog(log, burst=3, interval_s=30.0)
        self.snapshot()

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        model = self.model
        found: dict[str, torch.optim.Optimizer] = {
            "actor": model.actor.optimizer,
            "critic": model.critic.optimizer,
        }
        for name, optimizer in (
            ("ent_coef", getattr(model, "ent_coef_optimizer", None)),  # SAC's learned entropy coefficient
            ("sde", getattr(model.policy, "sde_optimizer", None)),  # TD3 + gSDE's exploration std
        ):
            if isinstance(optimizer, torch.optim.Optimizer):
                found[name] = optimizer
        return found

    def _tensors(self) -> list[torch.Tensor]:
        tensors: list[torch.Tensor] = list(self.model.policy.parameters())
        log_ent_coef = getattr(self.model, "log_ent_coef", None)
        if isinstance(log_ent_coef, torch.Tensor):
            tensors.append(log_ent_coef)
        return tensors

    def snapshot(self) -> None:
        """Remember the current state as the last good one (call it only when it is finite)."""
        model = self.model
        log_ent_coef = getattr(model, "log_ent_coef", None)
        self._saved = {
            "policy": clone_state(model.policy.state_dict()),
            "optimizers": {name: clone_state(opt.state_dict()) for name, opt in self._optimizers().items()},
            "log_ent_coef": log_ent_coef.detach().clone() if isinstance(log_ent_coef, torch.Tensor) else None,
        }

    def finite(self) -> str:
        """ "" if the logged losses and every parameter are finite, else what is not."""
        for name in LOSSES:
            value = self.model.logger.name_to_value.get(name)
            if isinstance(value, int | float) and not math.isfinite(value):
                return f"{name} is {value}"
        with torch.no_grad():
            for tensor in self._tensors():
                if not bool(torch.isfinite(tensor).all()):
                    return "a parameter is not finite"
        return ""

    def train(self, gradient_steps: int, batch_size: int) -> bool:
        """One chunk of SAC.train(); False (and the last good state back) if it went non-finite."""
        try:
            self.model.train(gradient_steps=gradient_steps, batch_size=batch_size)
            problem = self.finite()
        except (ValueError, RuntimeError, FloatingPointError) as error:
            problem = f"train() raised {type(error).__name__}: {str(error)[:160]}"
        if not problem:
            return True
        self.restore()
        self.bad_chunks += 1
        self.bad_updates += gradient_steps
        self._log.warning(
            "nonfinite",
            f"training produced non-finite values ({problem}); restored the last good model and "
            f"optimizer state ({self.bad_chunks} chunk(s), {self.bad_updates} gradient steps discarded)",
        )
        return False

    def restore(self) -> None:
        """Put the last snapshot back, in place (the optimizers keep their parameter objects)."""
        saved = self._saved
        model = self.model
        model.policy.load_state_dict(clone_state(saved["policy"]))
        for name, optimizer in self._optimizers().items():
            optimizer.load_state_dict(clone_state(saved["optimizers"][name]))
        log_ent_coef = getattr(model, "log_ent_coef", None)
        if isinstance(log_ent_coef, torch.Tensor) and saved["log_ent_coef"] is not None:
            with torch.no_grad():
                log_ent_coef.copy_(saved["log_ent_coef"])
        logger = model.logger
        for name in LOSSES:  # SB3's logger keeps three parallel maps: drop the bad values from all
            for values in (logger.name_to_value, logger.name_to_count, logger.name_to_excluded):
                values.pop(name, None)
