"""Which hyperparameter declaration an algorithm uses (torch-free): the learner, api, CLI and launcher
pick SAC's (:mod:`steady_shared.params.sac`) or PPO's / A2C's
(:mod:`steady_shared.params.on_policy`) here, by the run's algorithm name."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.params.run import ALGORITHMS
from steady_shared.params.sac import SACParams
from steady_shared.params.zoo_values import HyperparamError

__all__ = ["ALGORITHMS", "params_class", "parse_for"]

ParamsClass = type[SACParams] | type[PPOParams] | type[A2CParams]
_CLASSES: dict[str, ParamsClass] = {"sac": SACParams, "ppo": PPOParams, "a2c": A2CParams}
"""The declaration of each of the run options' ALGORITHMS (steady_shared.params.run)."""


def params_class(algorithm: str) -> ParamsClass:
    """The declaration of `algorithm` ("sac", "ppo" or "a2c"); HyperparamError naming it otherwise."""
    cls = _CLASSES.get(algorithm) if isinstance(algorithm, str) else None
    if cls is None:
        raise HyperparamError("algorithm", f"expected one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    return cls


def parse_for(
    algorithm: str, raw: Mapping[str, Any], *, refuse: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """The given keys of `raw` typed and checked by `algorithm`'s declaration (:meth:`ZooParams.parse`)."""
    return params_class(algorithm).parse(raw, refuse=refuse)
