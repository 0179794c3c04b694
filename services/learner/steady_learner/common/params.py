"""SAC, PPO and A2C hyperparameters for SB3: the shared declarations (`steady_shared.params.sac`,
`steady_shared.params.on_policy`) plus what only the learner needs, the conversion to
`stable_baselines3.SAC` / `PPO` / `A2C` keyword arguments (activation classes, linear schedules) and
reading them from a Zoo file with overrides.

Every rule about names, types and ranges lives in `steady_shared`, which the api and the CLI use too;
nothing here re-checks a value. `n_timesteps` (the budget), `n_envs` (the workers) and `normalize`
(the learner's running statistics) are Steady's to apply: they are not SB3 constructor arguments.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch.nn as nn
from steady_shared.exploration.strategies import Exploration
from steady_shared.params import on_policy as on_policy_params
from steady_shared.params import sac as hyperparams
from steady_shared.params.by_algorithm import params_class
from steady_shared.params.sac import HyperparamError
from steady_shared.params.zoo_file import load_raw

__all__ = [
    "ACTIVATIONS",
    "A2CParams",
    "PPOParams",
    "ParamsError",
    "SACParams",
    "load_given",
    "load_params",
    "load_params_for",
]

ParamsError = HyperparamError
"""A hyperparameter was unknown or had a value the algorithm cannot use; the message names it."""

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "nn.ReLU": nn.ReLU,
    "nn.Tanh": nn.Tanh,
    "nn.ELU": nn.ELU,
    "nn.LeakyReLU": nn.LeakyReLU,
    "nn.SiLU": nn.SiLU,
}
"""torch classes of the activation names `steady_shared.params.sac.ACTIVATIONS` accepts."""


def _linear_schedule(initial: float) -> Callable[[float], float]:
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def sb3_schedule(value: float | str) -> float | Callable[[float], float]:
    """A typed Zoo schedule for SB3: ``lin_<x>`` becomes ``progress_remaining * x`` (the Zoo's
    SimpleLinearSchedule), a number stays a number."""
    return _linear_schedule(float(value[4:])) if isinstance(value, str) else value


def sb3_policy_kwargs(typed: dict[str, Any]) -> dict[str, Any]:
    """Typed policy_kwargs ready for SB3 (activation names turned into classes)."""
    kwargs = dict(typed)
    if "activation_fn" in kwargs:
        kwargs["activation_fn"] = ACTIVATIONS[kwargs["activation_fn"]]
    return kwargs


class SACParams(hyperparams.SACParams):
    """The shared SACParams (already validated and typed) with its SB3 form."""

    def sb3_policy_kwargs(self) -> dict[str, Any]:
        """policy_kwargs ready for SB3 (activation names turned into classes)."""
        return sb3_policy_kwargs(self.policy_kwargs)

    def sb3_kwargs(self, exploration: Exploration | None = None) -> dict[str, Any]:
        """Keyword arguments for `stable_baselines3.SAC` (everything but policy and env).

        The exploration strategy decides `use_sde` (gSDE and SDE strategies train an SDE policy, all
        others SAC's unstructured one) and `sde_sample_freq`; without one, the hyperparameters do."""
        use_sde = exploration.use_sde if exploration is not None else self.use_sde
        freq = exploration.sample_freq if exploration is not None and use_sde else self.sde_sample_freq
        return {
            "learning_rate": sb3_schedule(self.learning_rate),
            "buffer_size": self.buffer_size,
            "learning_starts": self.learning_starts,
            "batch_size": self.batch_size,
            "tau": self.tau,
            "gamma": self.gamma,
            "train_freq": self.train_every(),
            "gradient_steps": self.gradient_steps,
            "ent_coef": self.ent_coef,
            "target_update_interval": self.target_update_interval,
            "target_entropy": self.target_entropy,
            "use_sde": use_sde,
            "sde_sample_freq": freq if use_sde else -1,
            "use_sde_at_warmup": self.use_sde_at_warmup and use_sde,
            "policy_kwargs": self.sb3_policy_kwargs(),
        }


def _on_policy_kwargs(params: on_policy_params.OnPolicyParams) -> dict[str, Any]:
    return {
        "learning_rate": sb3_schedule(params.learning_rate),
        "n_steps": params.n_steps,
        "gamma": params.gamma,
        "gae_lambda": params.gae_lambda,
        "ent_coef": params.ent_coef,
        "vf_coef": params.vf_coef,
        "max_grad_norm": params.max_grad_norm,
        "use_sde": params.use_sde,
        "sde_sample_freq": params.sde_sample_freq,
        "normalize_advantage": params.normalize_advantage,
        "stats_window_size": params.stats_window_size,
        "policy_kwargs": sb3_policy_kwargs(params.policy_kwargs),
    }


class PPOParams(on_policy_params.PPOParams):
    """The shared PPOParams (already validated and typed) with its SB3 form."""

    def sb3_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for `stable_baselines3.PPO` (everything but policy and env)."""
        vf = self.clip_range_vf
        return {
            **_on_policy_kwargs(self),
            "batch_size": self.batch_size,
            "n_epochs": self.n_epochs,
            "clip_range": sb3_schedule(self.clip_range),
            "clip_range_vf": None if vf is None else sb3_schedule(vf),
            "target_kl": self.target_kl,
        }


class A2CParams(on_policy_params.A2CParams):
    """The shared A2CParams (already validated and typed) with its SB3 form."""

    def sb3_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for `stable_baselines3.A2C` (everything but policy and env)."""
        optimizer = {"use_rms_prop": self.use_rms_prop, "rms_prop_eps": self.rms_prop_eps}
        return {**_on_policy_kwargs(self), **optimizer}


_LEARNER_CLASSES: dict[str, type[SACParams] | type[PPOParams] | type[A2CParams]] = {
    "sac": SACParams,
    "ppo": PPOParams,
    "a2c": A2CParams,
}


def load_params_for(
    algorithm: str, path: str | None, overrides: list[str], env_id: str | None = None
) -> SACParams | PPOParams | A2CParams:
    """`algorithm`'s params ("sac", "ppo" or "a2c") from a YAML file (a bare mapping or a Zoo file keyed
    by env id) with `key=value` overrides on top; HyperparamError naming the first bad key."""
    params_class(algorithm)  # an unknown algorithm is named as such
    return _LEARNER_CLASSES[algorithm].from_zoo(load_raw(path, overrides, env_id))


def load_given(path: str | None, overrides: list[str], env_id: str | None = None) -> dict[str, Any]:
    """The hyperparameters a YAML file entry and `key=value` overrides give, typed and checked."""
    return hyperparams.parse_hyperparams(load_raw(path, overrides, env_id))


def load_params(path: str | None, overrides: list[str], env_id: str | None = None) -> SACParams:
    """Read a YAML file (either a bare mapping or a Zoo file keyed by env id), then apply overrides."""
    return SACParams.from_zoo(load_given(path, overrides, env_id))
