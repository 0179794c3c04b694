"""Exploration strategies a run can choose, their parameters and the SAC policy each one trains.

Every strategy is sampled on the robot side (``steady_actor.control.explorers``); the learner trains the SB3
policy whose action distribution matches it (:attr:`Exploration.distribution`):

========== ================= ==================================================================
name       distribution      what the actor does
========== ================= ==================================================================
gsde       sde_latent        gSDE: ``tanh(mu(s) + latent(s) @ theta)``, theta redrawn every n steps
sde_obs    sde_obs           original SDE: the noise is ``s @ theta`` (the observation, not the latent)
gaussian   squashed_gaussian SAC's unstructured ``tanh(mu(s) + std(s) * eps)``, eps drawn every step
normal     squashed_gaussian N(0, sigma^2) added to ``tanh(mu(s))`` (SB3's NormalActionNoise)
ou         squashed_gaussian Ornstein-Uhlenbeck noise added to the deterministic action ``tanh(mu(s))``
param_noise squashed_gaussian adaptive parameter-space noise on the actor's copy of the weights
none       squashed_gaussian ``tanh(mu(s))`` only
lowpass    squashed_gaussian unstructured noise, then a Butterworth low-pass filter on the commands
========== ================= ==================================================================

Parameters (all optional; unknown names are refused):

* ``gsde`` / ``sde_obs``: ``sample_freq`` (n >= 1, or -1 for once per episode; default: the
  hyperparameter ``sde_sample_freq``; a SAC learner turns -1 into SB3's every-rollout-start, see
  :meth:`steady_shared.params.sac.SACParams.sb3_resampling`);
* ``normal``: ``sigma`` (0.1, the paper's TD3 and the Zoo's ``noise_std``), in [-1, 1] units;
* ``ou``: ``sigma`` (0.2, as in the paper), ``theta`` (0.15) and ``dt`` (0.01), SB3's defaults;
* ``param_noise``: ``sigma`` (initial std of the weight perturbation, 0.2), ``desired_action_stddev``
  (0.2, the target distance in normalised action space), ``adoption_coefficient`` (1.01) and
  ``sample_freq`` (how often to redraw the perturbation, -1 = once per episode);
* ``lowpass``: ``cutoff_hz`` (2.0), ``order`` (2) and ``sample_hz`` (the filter's sampling rate; 0 =
  the actor's control rate, or the env's ``dt`` when the actor runs unpaced).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["STRATEGIES", "Exploration", "ExplorationError", "add_exploration_arguments"]

ParamValue = str | int | float | bool


class ExplorationError(ValueError):
    """An unknown strategy or a bad parameter; the message names it and what is allowed."""


@dataclass(frozen=True)
class _Strategy:
    distribution: str
    defaults: dict[str, ParamValue]


STRATEGIES: dict[str, _Strategy] = {
    "gsde": _Strategy("sde_latent", {"sample_freq": 0}),
    "sde_obs": _Strategy("sde_obs", {"sample_freq": 0}),
    "gaussian": _Strategy("squashed_gaussian", {}),
    "normal": _Strategy("squashed_gaussian", {"sigma": 0.1}),
    "ou": _Strategy("squashed_gaussian", {"sigma": 0.2, "theta": 0.15, "dt": 0.01}),
    "param_noise": _Strategy(
        "squashed_gaussian",
        {"sigma": 0.2, "desired_action_stddev": 0.2, "adoption_coefficient": 1.01, "sample_freq": -1},
    ),
    "none": _Strategy("squashed_gaussian", {}),
    "lowpass": _Strategy("squashed_gaussian", {"cutoff_hz": 2.0, "order": 2, "sample_hz": 0.0}),
}
"""Strategy name -> matching SAC action distribution and default parameters (``sample_freq`` 0: take
the run's ``sde_sample_freq`` hyperparameter)."""


def _number(name: str, key: str, value: object, *, integer: bool) -> int | float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        kind = "an integer" if integer else "a number"
        raise ExplorationError(f"{name}.{key}: expected {kind}, got {value!r}")
    if integer:
        if isinstance(value, float) and not value.is_integer():
            raise ExplorationError(f"{name}.{key}: expected an integer, got {value!r}")
        return int(value)
    if not math.isfinite(value):
        raise ExplorationError(f"{name}.{key}: must be finite, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Exploration:
    """A validated strategy name and its complete parameters (defaults filled in).

    Build it with :meth:`parse`; ``params`` holds exactly the keys of the strategy's defaults.
    """

    name: str
    params: dict[str, ParamValue] = field(default_factory=dict)

    @classmethod
    def parse(
        cls, name: str, params: Mapping[str, Any] | None = None, *, sde_sample_freq: int = -1
    ) -> Exploration:
        """Validate ``name`` and ``params``; ``sde_sample_freq`` fills a ``sample_freq`` left at 0."""
        if name not in STRATEGIES:
            raise ExplorationError(
                f"unknown exploration strategy {name!r}; choose one of {', '.join(STRATEGIES)}"
            )
        strategy = STRATEGIES[name]
        given = dict(params or {})
        unknown = sorted(set(given) - set(strategy.defaults))
        if unknown:
            allowed = ", ".join(strategy.defaults) or "none"
            raise ExplorationError(f"{name}: unknown parameter(s) {', '.join(unknown)} (allowed: {allowed})")
        values: dict[str, ParamValue] = {}
        for key, default in strategy.defaults.items():
            value = given.get(key, default)
            values[key] = _number(name, key, value, integer=isinstance(default, int))
        if "sample_freq" in values:
            if values["sample_freq"] == 0:
                values["sample_freq"] = int(sde_sample_freq)
            if values["sample_freq"] == 0 or int(values["sample_freq"]) < -1:
                raise ExplorationError(
                    f"{name}.sample_freq: must be -1 (once per episode) or >= 1, got {values['sample_freq']}"
                )
        for key in ("sigma", "theta", "dt", "desired_action_stddev", "cutoff_hz"):
            if key in values and float(values[key]) <= 0:
                raise ExplorationError(f"{name}.{key}: must be > 0, got {values[key]}")
        if name == "param_noise" and float(values["adoption_coefficient"]) <= 1:
            raise ExplorationError(
                f"{name}.adoption_coefficient: must be > 1, got {values['adoption_coefficient']}"
            )
        if name == "lowpass":
            if not 1 <= int(values["order"]) <= 8:
                raise ExplorationError(f"{name}.order: must be 1 to 8, got {values['order']}")
            if float(values["sample_hz"]) < 0:
                raise ExplorationError(
                    f"{name}.sample_hz: must be >= 0 (0: control rate), got {values['sample_hz']}"
                )
        return cls(name, values)

    @property
    def distribution(self) -> str:
        """The action distribution of the SAC policy the learner trains for this strategy."""
        return STRATEGIES[self.name].distribution

    @property
    def use_sde(self) -> bool:
        """Whether the learner's SAC uses (g)SDE (``use_sde=True``)."""
        return self.distribution != "squashed_gaussian"

    @property
    def sample_freq(self) -> int:
        """The noise resample interval for strategies that have one, else -1."""
        return int(self.params.get("sample_freq", -1))

    def label(self) -> str:
        """A short name for tables: ``gsde-8``, ``gsde-episodic``, ``ou``..."""
        if "sample_freq" in self.params and self.name != "param_noise":
            freq = self.sample_freq
            return f"{self.name}-{'episodic' if freq == -1 else freq}"
        return self.name


def add_exploration_arguments(parser: argparse.ArgumentParser) -> None:
    """The run's strategy flags of the processes that choose it (steady-learner, steady-local):
    ``--exploration NAME`` (None when not given: gsde, or gaussian when use_sde is false) and
    ``-e/--exploration-param KEY=VALUE``, repeatable, parsed by :meth:`Exploration.parse`."""
    parser.add_argument(
        "--exploration",
        choices=sorted(STRATEGIES),
        default=None,
        help="Exploration strategy of the run (default: gsde, or gaussian when use_sde is false).",
    )
    parser.add_argument(
        "-e",
        "--exploration-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="One parameter of the strategy, e.g. sample_freq=8 (gsde) or sigma=0.2 (ou).",
    )
