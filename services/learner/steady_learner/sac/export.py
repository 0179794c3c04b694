"""Export the actor of a stable-baselines3 SAC model for the actors' numpy policy.

Three actors are supported, one per :data:`~steady_shared.policies.sac_actor.DISTRIBUTIONS`: gSDE
(``use_sde=True``), the observation-input SDE actor of :mod:`steady_learner.sac.sde_obs`, and SAC's
unstructured squashed Gaussian (``use_sde=False``, whose std comes from a ``log_std`` Linear layer).

:func:`export_actor` reads ``model.actor`` and returns the float32 arrays and the
:class:`~steady_shared.policies.sac_actor.PolicyConfig` that :meth:`SACActorPolicy.from_arrays
<steady_shared.policies.sac_actor.SACActorPolicy.from_arrays>` loads; :func:`action_bounds` gives the env-unit
bounds the numpy policy rescales to.  Only the setups the numpy policy reproduces exactly are
accepted; anything else raises ValueError with the reason.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.sac.policies import Actor
from steady_shared.policies.sac_actor import PolicyConfig
from torch import nn

from steady_learner.common.torch_export import activation_name, tensor_array
from steady_learner.sac.sde_obs import ObsSDEActor

__all__ = ["action_bounds", "export_actor"]


def export_actor(model: SAC) -> tuple[dict[str, np.ndarray], PolicyConfig]:
    """Copy ``model.actor`` into numpy arrays plus the config describing its structure.

    Array names: ``latent.{i}.weight`` / ``latent.{i}.bias`` for hidden layer ``i`` of
    ``latent_pi`` (torch layout ``[out, in]``), ``mu.weight``, ``mu.bias`` and ``log_std`` (SDE
    actors) or ``log_std.weight`` / ``log_std.bias`` (the unstructured actor).  All are fresh float32
    copies, safe to ship while training goes on.

    Raises ValueError when the model is not a SAC the numpy policy can reproduce: not a SAC,
    observations that are not a 1-D Box (images, dicts, discrete), a features
    extractor other than ``FlattenExtractor``, an unsupported or mixed activation, linear layers
    without bias, or extra modules in ``latent_pi`` / ``mu``.
    """
    if not isinstance(model, SAC):
        raise ValueError(f"export_actor expects a stable_baselines3 SAC model, got {type(model).__name__}.")
    actor = model.actor
    if not actor.use_sde:
        distribution = "squashed_gaussian"
    elif type(actor) is ObsSDEActor:
        distribution = "sde_obs"
    elif type(actor) is Actor:
        distribution = "sde_latent"
    else:
        raise ValueError(f"the numpy policy does not know the actor class {type(actor).__name__}.")
    obs_space = model.observation_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(
            "the numpy policy needs a 1-D Box observation space (no images, dicts or discrete), "
            f"got {obs_space}."
        )
    if type(actor.features_extractor) is not FlattenExtractor:
        raise ValueError(
            f"the numpy policy only supports FlattenExtractor, got {type(actor.features_extractor).__name__}."
        )
    if not isinstance(model.action_space, spaces.Box) or len(model.action_space.shape) != 1:
        raise ValueError(f"the numpy policy needs a 1-D Box action space, got {model.action_space}.")

    arrays: dict[str, np.ndarray] = {}
    modules = list(actor.latent_pi)
    if len(modules) % 2:
        raise ValueError(
            "latent_pi must alternate Linear and activation modules (found an odd module count)."
        )
    names: set[str] = set()
    net_arch: list[int] = []
    for i in range(0, len(modules), 2):
        linear, act = modules[i], modules[i + 1]
        if type(linear) is not nn.Linear or linear.bias is None:
            raise ValueError(f"latent_pi[{i}] must be an nn.Linear with bias, got {linear}.")
        names.add(activation_name(act))
        layer = i // 2
        arrays[f"latent.{layer}.weight"] = tensor_array(linear.weight)
        arrays[f"latent.{layer}.bias"] = tensor_array(linear.bias)
        net_arch.append(int(linear.out_features))
    if len(names) > 1:
        raise ValueError(f"latent_pi mixes activations {sorted(names)}; the numpy policy needs a single one.")
    if names:
        activation = names.pop()
    else:
        # No hidden layer: the activation is never applied, so any name describes the network.
        try:
            activation = activation_name(actor.activation_fn())
        except ValueError:
            activation = "relu"

    mu = actor.mu
    clip_mean = float(actor.clip_mean) if actor.use_sde else 0.0  # SB3 clips the mean only with gSDE
    if isinstance(mu, nn.Sequential):
        parts = list(mu)
        if (
            len(parts) != 2
            or type(parts[0]) is not nn.Linear
            or type(parts[1]) is not nn.Hardtanh
            or float(parts[1].min_val) != -clip_mean
            or float(parts[1].max_val) != clip_mean
        ):
            raise ValueError(
                f"actor.mu must be Linear or Linear + Hardtanh(-clip_mean, clip_mean), got {mu}."
            )
        mu_linear = parts[0]
    elif type(mu) is nn.Linear:
        if clip_mean > 0.0:
            raise ValueError(f"actor.clip_mean is {clip_mean} but actor.mu has no Hardtanh.")
        mu_linear = mu
    else:
        raise ValueError(f"actor.mu must be Linear or Linear + Hardtanh, got {mu}.")
    if mu_linear.bias is None:
        raise ValueError("actor.mu's Linear layer must have a bias.")
    arrays["mu.weight"] = tensor_array(mu_linear.weight)
    arrays["mu.bias"] = tensor_array(mu_linear.bias)
    if distribution == "squashed_gaussian":
        log_std = actor.log_std
        if type(log_std) is not nn.Linear or log_std.bias is None:
            raise ValueError(f"actor.log_std must be an nn.Linear with bias, got {log_std}.")
        arrays["log_std.weight"] = tensor_array(log_std.weight)
        arrays["log_std.bias"] = tensor_array(log_std.bias)
    else:
        arrays["log_std"] = tensor_array(actor.log_std)

    config = PolicyConfig(
        activation=activation,
        clip_mean=max(clip_mean, 0.0),
        use_expln=bool(actor.use_expln),
        full_std=bool(actor.full_std),
        net_arch=net_arch,
        distribution=distribution,
    )
    return arrays, config


def action_bounds(model: SAC) -> tuple[np.ndarray, np.ndarray]:
    """Float32 copies of the model's action-space bounds ``(low, high)`` in env units.

    Raises ValueError for a non-Box action space or non-finite bounds (the tanh-squashed policy
    rescales to ``[low, high]`` and needs both finite).
    """
    space = model.action_space
    if not isinstance(space, spaces.Box):
        raise ValueError(f"the numpy policy needs a Box action space, got {space}.")
    low = np.asarray(space.low, dtype=np.float32).copy()
    high = np.asarray(space.high, dtype=np.float32).copy()
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise ValueError("action bounds must be finite for a tanh-squashed SAC policy.")
    return low, high
