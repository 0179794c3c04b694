"""Per-run limits on what actors may send: plausible values in a batch, usable spaces in a hello.

The codec already refuses NaN and infinity. These checks refuse finite values that would still poison
training (3e38 rewards overflow the critic's loss to inf), and action spaces SAC cannot be built for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from steady_shared.protocol.messages import TransitionBatch

DEFAULT_MAX_ABS_OBSERVATION = 1e6
DEFAULT_MAX_ABS_REWARD = 1e6


class OutOfBounds(ValueError):
    """A batch holds a value beyond the run's bound; ``str()`` names the field and the bound, `kind`
    the counter it is refused under (`transport/rejected/<kind>`)."""

    def __init__(self, message: str, kind: str = "out_of_bounds") -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class ValueBounds:
    """Largest magnitude an observation (and next observation) or a reward may have in this run.

    Actions: with ``max_abs_action`` None (SAC, which stores squashed actions) they must lie in the
    run's action space (checked against the spaces, with the codec's tolerance). PPO and A2C store the
    unclipped samples of their Gaussian, which may lie outside the space: their runs set
    ``max_abs_action`` and actions then only need a magnitude within it (the codec refuses NaN and
    infinity already)."""

    max_abs_observation: float = DEFAULT_MAX_ABS_OBSERVATION
    max_abs_reward: float = DEFAULT_MAX_ABS_REWARD
    max_abs_action: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_abs_observation", "max_abs_reward", "max_abs_action"):
            value = getattr(self, name)
            if value is None and name == "max_abs_action":
                continue
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")

    @property
    def actions_in_space(self) -> bool:
        """True if actions must lie in the action space (no `max_abs_action`)."""
        return self.max_abs_action is None

    def check(self, batch: TransitionBatch) -> None:
        """Raise `OutOfBounds` if any observation, reward or (with `max_abs_action`) action of
        ``batch`` exceeds its bound."""
        checked = [
            ("observations", self.max_abs_observation),
            ("next_observations", self.max_abs_observation),
            ("rewards", self.max_abs_reward),
        ]
        if self.max_abs_action is not None:
            checked.append(("actions", self.max_abs_action))
        for field, bound in checked:
            values = getattr(batch, field)
            if values.size and (largest := max(float(values.max()), -float(values.min()))) > bound:
                outside = int(np.count_nonzero(np.abs(values) > bound))
                raise OutOfBounds(
                    f"transition_batch.{field}: {outside} value{'s' if outside != 1 else ''} beyond this "
                    f"run's bound of {bound:g} in magnitude (largest {largest:g})"
                )
