"""Which hyperparameter declaration an algorithm uses (torch-free): the learner, api, CLI and launcher
pick SAC's (:mod:`steady_shared.params.sac`) or PPO's / A2C's
(:mod:`steady_shared.params.on_policy`) here, by the run's algorithm name."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.params.run import ALGORITHMS
from steady_shared.params.sac import SACParams
from steady_shared.params.td3 import TD3Params
from steady_shared.params.zoo_values import HyperparamError

__all__ = ["ALGORITHMS", "from_zoo", "params_class", "parse_for"]

Params = SACParams | TD3Params | PPOParams | A2CParams
ParamsClass = type[SACParams] | type[TD3Params] | type[PPOParams] | type[A2CParams]
_CLASSES: dict[str, ParamsClass] = {"sac": SACParams, "td3": TD3Params, "ppo": PPOParams, "a2c": A2CParams}
"""The declaration of each of the run options' ALGORITHMS (steady_shared.params.run)."""


def params_class(algorithm: str) -> ParamsClass:
    """The declaration of `algorithm` ("sac", "td3", "ppo" or "a2c"); HyperparamError naming it otherwise."""
    cls = _CLASSES.get(algorithm) if isinstance(algorithm, str) else None
    if cls is None:
        raise HyperparamError("algorithm", f"expected one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    return cls


def parse_for(
    algorithm: str, raw: Mapping[str, Any], *, refuse: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """The given keys of `raw` typed and checked by `algorithm`'s declaration (:meth:`ZooParams.parse`);
    an error says so when `raw` is another algorithm's entry (:func:`from_zoo`)."""
    try:
        return params_class(algorithm).parse(raw, refuse=refuse)
    except HyperparamError as error:
        raise _naming_the_algorithm(algorithm, raw, error) from None


def from_zoo(algorithm: str, raw: Mapping[str, Any]) -> Params:
    """`algorithm`'s hyperparameters from an RL Zoo style mapping (:meth:`ZooParams.from_zoo`).

    When they do not fit `algorithm` but fit another one whole (a PPO entry read as SAC's: n_envs,
    n_steps, ...), the error names that algorithm and how to choose it, not only the first key."""
    try:
        return params_class(algorithm).from_zoo(raw)
    except HyperparamError as error:
        raise _naming_the_algorithm(algorithm, raw, error) from None


def _naming_the_algorithm(algorithm: str, raw: Mapping[str, Any], error: HyperparamError) -> HyperparamError:
    others = [name for name in ALGORITHMS if name != algorithm and _fits(name, raw)]
    if algorithm not in _CLASSES or not others:
        return error
    names = " or ".join(f"{name.upper()}'s" for name in others)
    reason = str(error).removeprefix(f"{error.key}: ")
    return HyperparamError(
        error.key,
        f"{reason} (these hyperparameters are {names}, not {algorithm.upper()}'s: choose the algorithm, "
        f"{' or '.join(others)}, with --algo for steady-local and steady-learner, --algorithm for "
        'steady runs create, "algorithm" in a run spec)',
    )


def _fits(algorithm: str, raw: Mapping[str, Any]) -> bool:
    try:
        _CLASSES[algorithm].from_zoo(raw)
    except (HyperparamError, TypeError):
        return False
    return True
