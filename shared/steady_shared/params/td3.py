"""TD3 hyperparameters as Steady accepts them, declared once (torch-free), with the RL Zoo's names
(``hyperparams/td3.yml``) and the paper's gSDE variant (its TD3 table: ``use_sde``, ``lr_sde``,
``log_std_init``).

SB3's TD3 has no gSDE; Steady's learner trains the paper's (``steady_learner.td3``): a deterministic
actor ``tanh(mu(s))`` plus ``latent(s) @ theta`` on the robot, whose exploration std is learned with
its own small on-policy objective (``lr_sde``, ``sde_max_grad_norm``, ``sde_ent_coef``).

Without gSDE, TD3 explores with action noise, written as the Zoo writes it: ``noise_type: normal``
(or ``ornstein-uhlenbeck``) with ``noise_std``, which become the run's ``normal`` (or ``ou``)
strategy; with neither, SB3's TD3 adds no noise at all, and neither does Steady's (strategy ``none``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import (
    ALWAYS_REFUSED,
    NOT_APPLICABLE,
    OffPolicyParams,
    about,
    activation,
    net_arch_parser,
    policy_kwargs_parser,
)
from steady_shared.params.zoo_values import HyperparamError, integer, real, schedule

__all__ = ["NOISE_TYPES", "TD3_STRATEGIES", "TD3Params", "check_td3_exploration"]

NOISE_TYPES = {"normal": "normal", "ornstein-uhlenbeck": "ou"}
"""The Zoo's noise_type values and the exploration strategy each one is."""
TD3_STRATEGIES = ("gsde", "normal", "ou", "param_noise", "none")
"""Strategies a TD3 run can explore with (its actor is deterministic: no SAC Gaussian to sample)."""

TD3_POLICY_KWARGS = ("net_arch", "activation_fn", "n_critics", "log_std_init")

_REFUSED: dict[str, str] = {
    **{key: reason for key, reason in NOT_APPLICABLE.items() if key not in ("noise_type", "noise_std")},
    **ALWAYS_REFUSED,
}

policy_kwargs = policy_kwargs_parser(
    {
        "net_arch": net_arch_parser(("pi", "qf"), both=True),
        "activation_fn": activation,
        "n_critics": integer(1, 10),
        "log_std_init": real(-20.0, 20.0),
    }
)
"""TD3's policy_kwargs (``log_std_init``: the gSDE variant's initial log std)."""


def noise_type(value: Any) -> str:
    if value not in NOISE_TYPES:
        raise ValueError(f"expected one of {', '.join(NOISE_TYPES)}, got {value!r}")
    return str(value)


@dataclass(frozen=True)
class TD3Params(OffPolicyParams):
    """Hyperparameters of one TD3 run (SB3's defaults), with the RL Zoo's names."""

    ALGORITHM: ClassVar[str] = "TD3"
    REFUSED: ClassVar[Mapping[str, str]] = _REFUSED

    learning_rate: float | str = field(
        default=1e-3,
        metadata=about(
            schedule,
            "number > 0, or lin_<x>",
            "Adam's learning rate of the actor and critics; lin_<x> decays linearly to 0.",
        ),
    )
    policy_delay: int = field(
        default=2,
        metadata=about(
            integer(1, 10**6),
            "int >= 1",
            "Update the actor and the targets once every this many critic steps.",
        ),
    )
    target_policy_noise: float = field(
        default=0.2,
        metadata=about(real(0.0, 10.0), "number >= 0", "Std of the smoothing noise on the target action."),
    )
    target_noise_clip: float = field(
        default=0.5,
        metadata=about(real(0.0, 10.0), "number >= 0", "Clip of the target smoothing noise."),
    )
    noise_type: str | None = field(
        default=None,
        metadata=about(
            noise_type,
            "normal or ornstein-uhlenbeck",
            "Action noise, as the Zoo writes it (the run's normal or ou strategy); none: no noise, as SB3.",
        ),
    )
    noise_std: float | None = field(
        default=None,
        metadata=about(
            real(0.0, 10.0, low_open=True),
            "number > 0",
            "Std of the action noise in [-1, 1] units (with noise_type; the Zoo's default 0.1 without).",
        ),
    )
    lr_sde: float = field(
        default=1.5e-3,
        metadata=about(
            real(0.0, 1.0, low_open=True),
            "number in (0, 1]",
            "gSDE: learning rate of the exploration std and its value function (the paper's 1.5e-3).",
        ),
    )
    sde_max_grad_norm: float = field(
        default=1.0,
        metadata=about(
            real(0.0, 1e6, low_open=True), "number > 0", "gSDE: gradient-norm clip of the log std's step."
        ),
    )
    sde_ent_coef: float = field(
        default=0.0,
        metadata=about(
            real(0.0, 1e3), "number >= 0", "gSDE: entropy bonus of the exploration std's objective."
        ),
    )
    policy_kwargs: dict[str, Any] = field(
        default_factory=dict,
        metadata=about(
            policy_kwargs, "mapping or dict(...)", f"Policy network options: {', '.join(TD3_POLICY_KWARGS)}."
        ),
    )

    def check(self) -> None:
        if self.use_sde and self.noise_type is not None:
            raise HyperparamError(
                "noise_type", "use_sde already explores with gSDE: leave noise_type out, or use_sde false"
            )
        if self.noise_std is not None and self.noise_type is None:
            raise HyperparamError("noise_std", "needs a noise_type (normal or ornstein-uhlenbeck)")
        if "log_std_init" in self.policy_kwargs and not self.use_sde:
            raise HyperparamError("policy_kwargs", "log_std_init is the gSDE variant's: set use_sde true")

    def implied_exploration(self) -> Exploration:
        """The strategy the hyperparameters imply: gsde with use_sde, the noise_type's action noise
        (its sigma noise_std), else none (SB3's TD3 without action_noise)."""
        if self.use_sde:
            return Exploration.parse("gsde", sde_sample_freq=self.sde_sample_freq)
        if self.noise_type is not None:
            sigma = {} if self.noise_std is None else {"sigma": self.noise_std}
            return Exploration.parse(NOISE_TYPES[self.noise_type], sigma)
        return Exploration.parse("none")


def check_td3_exploration(params: TD3Params, given: Mapping[str, Any], strategy: Exploration) -> None:
    """A strategy chosen besides the hyperparameters must be one TD3 can use and agree with what they
    say (HyperparamError naming the key, ValueError for the strategy)."""
    if strategy.name not in TD3_STRATEGIES:
        hint = " (SB3's NormalActionNoise is normal)" if strategy.name == "gaussian" else ""
        raise ValueError(
            f"TD3's actor is deterministic: it explores with {', '.join(TD3_STRATEGIES)}, not "
            f"{strategy.name}{hint}"
        )
    if "use_sde" in given and params.use_sde != (strategy.name == "gsde"):
        raise HyperparamError(
            "use_sde",
            f"{str(params.use_sde).lower()} disagrees with the exploration strategy {strategy.name!r}",
        )
    if params.noise_type is not None:
        implied = params.implied_exploration()
        if implied.name != strategy.name or (
            params.noise_std is not None and implied.params.get("sigma") != strategy.params.get("sigma")
        ):
            raise HyperparamError(
                "noise_type",
                f"{params.noise_type} (noise_std {params.noise_std}) disagrees with the exploration strategy "
                f"{strategy.name} {strategy.params}: give one of them",
            )
