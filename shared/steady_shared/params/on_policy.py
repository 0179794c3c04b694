"""PPO and A2C hyperparameters as Steady accepts them, declared once (torch-free), in the style of
:mod:`steady_shared.params.sac` (SAC): each field carries its parser and meaning, names and value
forms are the RL Zoo's (``hyperparams/ppo.yml``, ``a2c.yml``), defaults are stable-baselines3
2.9.2's constructor defaults.

Zoo forms: ``lin_<x>`` schedules for ``learning_rate`` and PPO's ``clip_range`` /
``clip_range_vf``, ``n_timesteps: !!float 1e6`` read as the int 1000000, ``policy_kwargs`` as a
mapping or the Zoo's ``"dict(...)"`` string, ``normalize`` as a bool or VecNormalize's keywords
(:mod:`steady_shared.params.normalize`). ``n_envs`` is the number of parallel workers (robots), each
stepping one environment with its own exploration matrix: a round trains on ``n_envs * n_steps``
transitions, as SB3's rollout buffer of ``n_envs`` environments.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from steady_shared.params.normalize import NormalizeSpec
from steady_shared.params.sac import (
    ALWAYS_REFUSED,
    N_TIMESTEPS_ABOUT,
    NORMALIZE_ABOUT,
    ZooParams,
    about,
    activation,
    net_arch_parser,
    policy_kwargs_parser,
)
from steady_shared.params.zoo_values import HyperparamError, boolean, integer, optional, real, schedule_up_to

__all__ = ["ON_POLICY_NOT_APPLICABLE", "ON_POLICY_POLICY_KWARGS", "A2CParams", "OnPolicyParams", "PPOParams"]

_ON_POLICY_POLICY_KWARG_PARSERS = {
    "net_arch": net_arch_parser(("pi", "vf"), both=False),
    "activation_fn": activation,
    "log_std_init": real(-20.0, 20.0),
    "ortho_init": boolean,
    "use_expln": boolean,
    "full_std": boolean,
    "squash_output": boolean,
}
ON_POLICY_POLICY_KWARGS = tuple(_ON_POLICY_POLICY_KWARG_PARSERS)
"""policy_kwargs keys of SB3's ActorCriticPolicy that the robots' numpy actor-critic reproduces
(ortho_init only changes the initial weights, which the robots receive)."""
_POLICY_KWARGS_REFUSED = {
    "optimizer_class": "the optimizer is SB3's: Adam for PPO, RMSprop for A2C with use_rms_prop",
    "optimizer_kwargs": "the optimizer is SB3's: set A2C's rms_prop_eps, or use_rms_prop: false for Adam",
    "features_extractor_class": "the numpy actor-critic reproduces SB3's FlattenExtractor only",
    "features_extractor_kwargs": "the numpy actor-critic reproduces SB3's FlattenExtractor only",
}

_NO_ACTION_NOISE = "PPO and A2C explore with their policy's own distribution (use_sde for gSDE)"
ON_POLICY_NOT_APPLICABLE: dict[str, str] = {
    **ALWAYS_REFUSED,
    "rollout_buffer_class": "the learner fills SB3's plain RolloutBuffer from the workers' rollouts",
    "rollout_buffer_kwargs": "the learner fills SB3's plain RolloutBuffer from the workers' rollouts",
    "noise_type": _NO_ACTION_NOISE,
    "noise_std": _NO_ACTION_NOISE,
    "action_noise": _NO_ACTION_NOISE,
}
"""Zoo (and SB3 constructor) keys that cannot apply to a Steady PPO or A2C learner, with the reason."""

_LEARNING_RATE = about(
    schedule_up_to(1.0),
    "number in (0, 1], or lin_<x>",
    "The optimizer's learning rate; lin_<x> decays linearly from x to 0 over the budget.",
)
_N_STEPS = about(
    integer(1, 10**6),
    "int 1..1e6",
    "Steps each worker collects per rollout with one weights version; a round is n_envs * n_steps.",
)
_GAE_LAMBDA = about(real(0.0, 1.0), "[0, 1]", "GAE's bias/variance trade-off (1: Monte Carlo returns).")
_NORMALIZE_ADVANTAGE = about(boolean, "bool", "Normalize the advantages of each minibatch.")


@dataclass(frozen=True)
class OnPolicyParams(ZooParams):
    """What PPO and A2C share (SB3's OnPolicyAlgorithm), with PPO's defaults where they differ."""

    REFUSED: ClassVar[Mapping[str, str]] = ON_POLICY_NOT_APPLICABLE

    learning_rate: float | str = field(default=3e-4, metadata=_LEARNING_RATE)
    n_steps: int = field(default=2048, metadata=_N_STEPS)
    gamma: float = field(default=0.99, metadata=about(real(0.0, 1.0), "[0, 1]", "Discount factor."))
    gae_lambda: float = field(default=0.95, metadata=_GAE_LAMBDA)
    ent_coef: float = field(
        default=0.0, metadata=about(real(0.0, 1e3), "[0, 1000]", "Entropy coefficient of the loss.")
    )
    vf_coef: float = field(
        default=0.5, metadata=about(real(0.0, 1e3), "[0, 1000]", "Value-function coefficient of the loss.")
    )
    max_grad_norm: float = field(
        default=0.5,
        metadata=about(real(0.0, 1e6, low_open=True), "(0, 1e6]", "Gradients are clipped to this norm."),
    )
    use_sde: bool = field(
        default=False,
        metadata=about(
            boolean, "bool", "Explore with gSDE (an exploration matrix per worker), not Gaussian noise."
        ),
    )
    sde_sample_freq: int = field(
        default=-1,
        metadata=about(
            integer(1, 10**6, minus_one=True),
            "-1 or int >= 1",
            "Each worker redraws its gSDE matrix every n steps of a rollout; -1: at rollout start only.",
        ),
    )
    normalize_advantage: bool = field(default=True, metadata=_NORMALIZE_ADVANTAGE)
    stats_window_size: int = field(
        default=100,
        metadata=about(integer(1, 10**6), "int 1..1e6", "Episodes averaged in the rollout/ep_* metrics."),
    )
    policy_kwargs: dict[str, Any] = field(
        default_factory=dict,
        metadata=about(
            policy_kwargs_parser(_ON_POLICY_POLICY_KWARG_PARSERS, _POLICY_KWARGS_REFUSED),
            "mapping or dict(...)",
            f"Policy network options: {', '.join(ON_POLICY_POLICY_KWARGS)}.",
        ),
    )
    n_envs: int = field(
        default=1,
        metadata=about(
            integer(1, 4096),
            "int 1..4096",
            "The number of parallel workers (robots), each its own env and exploration matrix.",
        ),
    )
    normalize: NormalizeSpec | None = field(default=None, metadata=NORMALIZE_ABOUT)
    n_timesteps: int = field(default=100_000, metadata=N_TIMESTEPS_ABOUT)

    def check(self) -> None:
        """SB3's rules between keys: squashing needs gSDE; normalized advantages need 2+ samples."""
        if self.policy_kwargs.get("squash_output") and not self.use_sde:
            raise HyperparamError("policy_kwargs", "squash_output needs use_sde: true (as in SB3)")
        if self.normalize_advantage and self.n_steps * self.n_envs < 2:
            raise HyperparamError(
                "n_steps",
                f"n_steps * n_envs must be > 1 with normalize_advantage (got {self.n_steps} * "
                f"{self.n_envs}): the advantage of one sample cannot be normalized",
            )


@dataclass(frozen=True)
class PPOParams(OnPolicyParams):
    """Hyperparameters of one PPO run (SB3 ``PPO``), with the RL Zoo's names. Frozen: stored with the run."""

    ALGORITHM: ClassVar[str] = "PPO"

    batch_size: int = field(
        default=64, metadata=about(integer(1, 10**6), "int 1..1e6", "Minibatch size of each gradient step.")
    )
    n_epochs: int = field(
        default=10, metadata=about(integer(1, 10**4), "int 1..1e4", "Passes over each round's rollouts.")
    )
    clip_range: float | str = field(
        default=0.2,
        metadata=about(
            schedule_up_to(100.0),
            "number in (0, 100], or lin_<x>",
            "PPO's clipping of the probability ratio; lin_<x> decays from x to 0 over the budget.",
        ),
    )
    clip_range_vf: float | str | None = field(
        default=None,
        metadata=about(
            optional(schedule_up_to(1e6)),
            "null, number in (0, 1e6], or lin_<x>",
            "Clipping of the value change (in reward units); null: no value clipping.",
        ),
    )
    target_kl: float | None = field(
        default=None,
        metadata=about(
            optional(real(0.0, 100.0, low_open=True)),
            "null or number in (0, 100]",
            "Stop a round's epochs early when the approximate KL exceeds 1.5 * target_kl; null: never.",
        ),
    )

    def check(self) -> None:
        super().check()
        if self.normalize_advantage and self.batch_size < 2:
            raise HyperparamError("batch_size", "must be > 1 with normalize_advantage (SB3 asserts it)")


@dataclass(frozen=True)
class A2CParams(OnPolicyParams):
    """Hyperparameters of one A2C run (SB3 ``A2C``), with the RL Zoo's names. Frozen: stored with the run."""

    ALGORITHM: ClassVar[str] = "A2C"

    learning_rate: float | str = field(default=7e-4, metadata=_LEARNING_RATE)
    n_steps: int = field(default=5, metadata=_N_STEPS)
    gae_lambda: float = field(default=1.0, metadata=_GAE_LAMBDA)
    normalize_advantage: bool = field(default=False, metadata=_NORMALIZE_ADVANTAGE)
    use_rms_prop: bool = field(
        default=True,
        metadata=about(boolean, "bool", "Optimize with RMSprop (alpha 0.99, as A2C's paper); false: Adam."),
    )
    rms_prop_eps: float = field(
        default=1e-5,
        metadata=about(real(0.0, 1.0, low_open=True), "(0, 1]", "RMSprop's epsilon (with use_rms_prop)."),
    )
