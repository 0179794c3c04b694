"""SAC, PPO and A2C hyperparameters for SB3: what only the learner needs on top of the shared
declarations (`steady_shared.params.sac.SACParams`, `steady_shared.params.on_policy.PPOParams` /
`A2CParams`, the one class of each name), the conversion to `stable_baselines3.SAC` / `PPO` / `A2C`
keyword arguments (`sb3_kwargs`: activation classes, linear schedules) and reading them from a Zoo
file with overrides.

Every rule about names, types and ranges lives in `steady_shared`, which the api and the CLI use too;
nothing here re-checks a value. `n_timesteps` (the budget), `n_envs` (the workers) and `normalize`
(the learner's running statistics) are Steady's to apply: they are not SB3 constructor arguments.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch.nn as nn
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.by_algorithm import from_zoo, parse_for
from steady_shared.params.on_policy import A2CParams, OnPolicyParams, PPOParams
from steady_shared.params.sac import HyperparamError, OffPolicyParams, SACParams
from steady_shared.params.td3 import TD3Params
from steady_shared.params.zoo_file import load_raw

__all__ = [
    "ACTIVATIONS",
    "ParamsError",
    "load_given",
    "load_params",
    "load_params_for",
    "sb3_kwargs",
    "sb3_policy_kwargs",
    "sb3_schedule",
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


def _off_policy_kwargs(params: OffPolicyParams) -> dict[str, Any]:
    """What SAC's and TD3's constructors share: the replay and the training schedule."""
    return {
        "learning_rate": sb3_schedule(params.learning_rate),
        "buffer_size": params.buffer_size,
        "learning_starts": params.learning_starts,
        "batch_size": params.batch_size,
        "tau": params.tau,
        "gamma": params.gamma,
        "train_freq": params.train_every(),
        "gradient_steps": params.gradient_steps,
    }


def _sac_kwargs(params: SACParams, exploration: Exploration | None) -> dict[str, Any]:
    use_sde = exploration.use_sde if exploration is not None else params.use_sde
    freq = exploration.sample_freq if exploration is not None and use_sde else params.sde_sample_freq
    return {
        **_off_policy_kwargs(params),
        "ent_coef": params.ent_coef,
        "target_update_interval": params.target_update_interval,
        "target_entropy": params.target_entropy,
        "use_sde": use_sde,
        "sde_sample_freq": freq if use_sde else -1,
        "use_sde_at_warmup": params.use_sde_at_warmup and use_sde,
        "policy_kwargs": sb3_policy_kwargs(params.policy_kwargs),
    }


def _td3_kwargs(params: TD3Params) -> dict[str, Any]:
    """TD3's own keys; the gSDE ones go to the policy (`steady_learner.td3.policy.GSDETD3Policy`)."""
    return {
        **_off_policy_kwargs(params),
        "policy_delay": params.policy_delay,
        "target_policy_noise": params.target_policy_noise,
        "target_noise_clip": params.target_noise_clip,
        "policy_kwargs": {
            **sb3_policy_kwargs(params.policy_kwargs),
            "use_sde": params.use_sde,
            "lr_sde": params.lr_sde,
        },
    }


def _on_policy_kwargs(params: OnPolicyParams) -> dict[str, Any]:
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


def sb3_kwargs(
    params: SACParams | TD3Params | PPOParams | A2CParams, exploration: Exploration | None = None
) -> dict[str, Any]:
    """Keyword arguments for the SB3 class of `params`' algorithm, `stable_baselines3.SAC`, `PPO` or
    `A2C` (everything but policy and env).

    For SAC the exploration strategy decides `use_sde` (gSDE and SDE strategies train an SDE policy,
    all others SAC's unstructured one) and `sde_sample_freq`; without one, the hyperparameters do.
    PPO and A2C explore with their policy's own distribution, which their hyperparameters choose: an
    `exploration` there is a ValueError."""
    if isinstance(params, SACParams):
        return _sac_kwargs(params, exploration)
    if isinstance(params, TD3Params):
        return _td3_kwargs(params)  # the strategy follows the params (checked by the learner)
    if exploration is not None:
        raise ValueError(
            f"{type(params).__name__}: PPO and A2C take use_sde and sde_sample_freq from their "
            "hyperparameters, not from an exploration strategy"
        )
    if isinstance(params, PPOParams):
        vf = params.clip_range_vf
        return {
            **_on_policy_kwargs(params),
            "batch_size": params.batch_size,
            "n_epochs": params.n_epochs,
            "clip_range": sb3_schedule(params.clip_range),
            "clip_range_vf": None if vf is None else sb3_schedule(vf),
            "target_kl": params.target_kl,
        }
    optimizer = {"use_rms_prop": params.use_rms_prop, "rms_prop_eps": params.rms_prop_eps}
    return {**_on_policy_kwargs(params), **optimizer}


def load_params_for(
    algorithm: str, path: str | None, overrides: list[str], env_id: str | None = None
) -> SACParams | TD3Params | PPOParams | A2CParams:
    """`algorithm`'s params ("sac", "td3", "ppo" or "a2c") from a YAML file (a bare mapping or a Zoo file
    keyed
    by env id) with `key=value` overrides on top; HyperparamError naming the first bad key."""
    return from_zoo(algorithm, load_raw(path, overrides, env_id))


def load_given(
    path: str | None, overrides: list[str], env_id: str | None = None, algorithm: str = "sac"
) -> dict[str, Any]:
    """The hyperparameters a YAML file entry and `key=value` overrides give, typed and checked as
    `algorithm`'s."""
    return parse_for(algorithm, load_raw(path, overrides, env_id))


def load_params(path: str | None, overrides: list[str], env_id: str | None = None) -> SACParams:
    """Read a YAML file (either a bare mapping or a Zoo file keyed by env id), then apply overrides."""
    return SACParams.from_zoo(load_given(path, overrides, env_id))
