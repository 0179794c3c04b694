"""Making the environment an actor controls: a gymnasium id, or `module:factory` for a real robot.

A real robot plugs in as a factory returning a `gymnasium.Env` whose `step()` sends the command to the
hardware and returns the next measurement. Wrappers are given as `module:Class` and applied in order.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from steady_actor.envs.errors import EnvSpecError
from steady_actor.envs.wrappers import make_named_wrapper

log = logging.getLogger(__name__)

BULLET_MODULE = "pybullet_envs_gymnasium"


def load_object(path: str) -> Any:
    """Import `module:attribute`."""
    module_name, sep, attribute = path.partition(":")
    if not sep or not module_name or not attribute:
        raise EnvSpecError(f"{path!r} must look like module:attribute")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise EnvSpecError(f"cannot import {module_name!r} for {path!r}: {error}") from None
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise EnvSpecError(f"module {module_name!r} has no attribute {attribute!r}") from None


def implicit_imports(spec: str) -> list[str]:
    """Modules `make_env` imports for `spec` without being told: PyBullet's envs register with
    gymnasium when `pybullet_envs_gymnasium` is imported (the actor's [bullet] extra)."""
    return [BULLET_MODULE] if "Bullet" in spec and ":" not in spec else []


def make_env(
    spec: str,
    *,
    kwargs: dict[str, Any] | None = None,
    wrappers: list[str] | None = None,
    imports: list[str] | None = None,
) -> gym.Env[Any, Any]:
    """Build the env named by `spec` (a registered id or `module:factory`) and wrap it."""
    kwargs = kwargs or {}
    for module_name in imports or []:
        try:
            importlib.import_module(module_name)
        except ImportError as error:
            raise EnvSpecError(f"cannot import {module_name!r}: {error}") from None
    for module_name in implicit_imports(spec):
        try:
            importlib.import_module(module_name)
        except ImportError:
            raise EnvSpecError(
                f"{spec} needs {module_name}: install the actor with its [bullet] extra"
            ) from None
    env: gym.Env[Any, Any]
    if ":" in spec and spec.split(":", 1)[0] not in gym.registry:
        factory = load_object(spec)
        if not callable(factory):
            raise EnvSpecError(f"{spec!r} is not callable")
        env = _call_factory(spec, factory, kwargs)
    else:
        try:
            env = gym.make(spec, **kwargs)
        except gym.error.Error as error:
            raise EnvSpecError(f"cannot make env {spec!r}: {error}") from None
    for wrapper_path in wrappers or []:
        if ":" not in wrapper_path:  # a registered name: `name` or `name,key=value,...`
            env = make_named_wrapper(env, wrapper_path)
            continue
        wrapper = load_object(wrapper_path)
        if not callable(wrapper):
            raise EnvSpecError(f"wrapper {wrapper_path!r} is not callable")
        env = wrapper(env)
    check_spaces(env)
    return env


def _call_factory(spec: str, factory: Callable[..., Any], kwargs: dict[str, Any]) -> gym.Env[Any, Any]:
    env = factory(**kwargs)
    if not isinstance(env, gym.Env):
        raise EnvSpecError(f"{spec} returned {type(env).__name__}, not a gymnasium.Env")
    return env


def check_spaces(env: gym.Env[Any, Any]) -> None:
    """Steady's SAC actors need a flat Box observation and a bounded Box action."""
    obs, act = env.observation_space, env.action_space
    if not isinstance(obs, gym.spaces.Box):
        raise EnvSpecError(f"observation space must be a Box, got {obs}")
    if not isinstance(act, gym.spaces.Box):
        raise EnvSpecError(f"action space must be a Box (continuous control), got {act}")
    if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
        raise EnvSpecError(f"action space must have finite bounds, got {act}")
