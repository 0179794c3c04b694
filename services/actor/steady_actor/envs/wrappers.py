"""Gymnasium wrappers for the paper's real-robot setup, selectable by name on the actor's command line.

The paper's appendix: "to improve smoothness of the final controller and tackle communication delays
(which would break Markov assumption), we augment the input with the previous observation and the
last action taken and add a small continuity cost to the reward", with the reward decomposed into a
primary and a secondary component.  Three wrappers implement that setup, torch-free:

* ``history`` (:class:`HistoryObservation`): observation ``[obs, prev_obs, last_action]``;
* ``continuity_penalty,weight=W`` (:class:`ContinuityPenalty`): reward ``primary - W * penalty``,
  the penalty being the per-step term of the paper's continuity cost, both terms in ``info``;
* ``time_feature[,max_steps=N][,test_mode=true]`` (:class:`TimeFeature`): appends the remaining
  time ``1 - t / max_steps``, like sb3_contrib's ``TimeFeatureWrapper``.

**Spec strings** (``--wrapper`` / ``make_env(wrappers=[...])``): ``name`` or
``name,key=value,key=value``.  Values are parsed as bool (``true`` / ``false``, any case), else int,
else float; anything else, an unknown name, an unknown or repeated key and a missing required key
are refused with :class:`~steady_actor.envs.build.EnvSpecError` listing what is valid.  A spec containing
``:`` is a ``module:Class`` path and is handled by :func:`steady_actor.envs.build.make_env` as before.
Wrappers apply in the order given; put ``continuity_penalty`` and ``history`` in either order,
``time_feature`` anywhere after the ``TimeLimit`` it reads its horizon from.

Every wrapper keeps flat float32 ``Box`` spaces and passes ``gymnasium.utils.env_checker.check_env``;
each records its constructor arguments (``gymnasium.utils.RecordConstructorArgs``), so ``env.spec``
lists it and ``gymnasium.make(env.spec)`` rebuilds the same stack.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from steady_shared.continuity import continuity_cost

from steady_actor.envs.errors import EnvSpecError

__all__ = [
    "WRAPPERS",
    "ContinuityPenalty",
    "HistoryObservation",
    "TimeFeature",
    "make_named_wrapper",
    "parse_wrapper_spec",
]

#: A value in a wrapper spec string.
SpecValue = bool | int | float


def _flat_box(name: str, space: gym.Space[Any], *, bounded: bool) -> gym.spaces.Box:
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(
            f"{name} space must be a 1-D Box (flatten it first, e.g. gymnasium.wrappers:FlattenObservation), "
            f"got {space}."
        )
    if bounded and not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
        raise ValueError(f"{name} space must have finite bounds, got {space}.")
    return space


class HistoryObservation(
    gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray], gym.utils.RecordConstructorArgs
):
    """Observation ``[obs_t, obs_{t-1}, a_{t-1}]``: the current and previous observation and the last action.

    With delays between command and measurement the current observation alone is not Markov; the
    paper's real-robot runs add the previous observation and the last action taken.  The space is
    the concatenation ``Box([obs.low, obs.low, act.low], [obs.high, obs.high, act.high])`` in float32
    (size ``2 * obs_dim + action_dim``).

    At reset there is no history yet: ``prev_obs`` is the reset observation itself and
    ``last_action`` is the **midpoint** ``(low + high) / 2`` of the action space, not zeros: it
    equals zeros for the usual symmetric spaces and, unlike zeros, always lies inside the bounds
    (so the observation stays in its space for asymmetric ranges such as ``[0, 1]`` grippers).
    The recorded action is the one passed to ``step``, clipped to the action bounds (what a bounded
    actuator receives; an in-bounds action, like every SAC action, is recorded unchanged).

    Raises ValueError unless the observation space is a 1-D Box and the action space a 1-D Box with
    finite bounds.
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        obs = _flat_box("observation", env.observation_space, bounded=False)
        act = _flat_box("action", env.action_space, bounded=True)
        self._obs_shape = obs.shape
        self._act_low = act.low.astype(np.float32)
        self._act_high = act.high.astype(np.float32)
        midpoint = (act.low.astype(np.float64) + act.high.astype(np.float64)) / 2
        self._initial_action = midpoint.astype(np.float32)
        self._initial_action.flags.writeable = False
        self.observation_space = gym.spaces.Box(
            low=np.concatenate([obs.low, obs.low, act.low]).astype(np.float32),
            high=np.concatenate([obs.high, obs.high, act.high]).astype(np.float32),
            dtype=np.float32,
        )
        self._prev_obs = np.zeros(obs.shape, dtype=np.float32)
        self._last_action = self._initial_action.copy()

    @property
    def initial_action(self) -> np.ndarray:
        """The ``last_action`` part of the observation at reset (the action-space midpoint, read-only)."""
        return self._initial_action

    def _obs(self, obs: Any) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float32).reshape(self._obs_shape)
        return arr

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        current = self._obs(obs)
        self._prev_obs = current
        self._last_action = self._initial_action.copy()
        return np.concatenate([current, current, self._last_action]), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        current = self._obs(obs)
        taken = np.asarray(action, dtype=np.float32).reshape(self._act_low.shape)
        self._last_action = np.clip(taken, self._act_low, self._act_high)
        out = np.concatenate([current, self._prev_obs, self._last_action])
        self._prev_obs = current
        return out, reward, terminated, truncated, info


class ContinuityPenalty(
    gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray], gym.utils.RecordConstructorArgs
):
    """Reward ``primary - weight * penalty`` with the per-step term of the paper's continuity cost.

    ``penalty_t = 100 * mean_j ((a_t[j] - a_{t-1}[j]) / (high[j] - low[j]))**2`` on the actions passed
    to ``step`` (env units, normalised by the action range), i.e.
    :func:`steady_shared.continuity.continuity_cost` of the pair ``[a_{t-1}, a_t]``.  The first step
    of an episode has no previous action and no penalty, so over an episode of ``T`` steps the
    penalties sum to ``(T - 1) * C`` where ``C`` is the episode's continuity cost as the control loop
    reports it.

    Every step's ``info`` gets ``reward_primary`` (the wrapped env's reward) and ``reward_penalty``
    (``weight * penalty_t``, what was actually subtracted), both floats, so the control loop can
    report the two terms separately; the returned reward is ``reward_primary - reward_penalty``.
    Actions with NaN/inf or the wrong shape are refused (ValueError) before they reach the env.

    Raises ValueError for a negative or non-finite ``weight`` or an action space that is not a 1-D
    Box with finite bounds.
    """

    def __init__(self, env: gym.Env[Any, Any], *, weight: float) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, weight=weight)
        gym.Wrapper.__init__(self, env)
        act = _flat_box("action", env.action_space, bounded=True)
        if isinstance(weight, bool) or not isinstance(weight, int | float | np.integer | np.floating):
            raise ValueError(f"weight must be a real number, got {weight!r}.")
        if not np.isfinite(weight) or weight < 0:
            raise ValueError(f"weight must be a non-negative finite number, got {weight!r}.")
        self._weight = float(weight)
        self._low = act.low.astype(np.float64)
        self._high = act.high.astype(np.float64)
        if not (self._low < self._high).all():
            raise ValueError(f"action space must have low < high in every dim, got {act}.")
        self._prev: np.ndarray | None = None

    @property
    def weight(self) -> float:
        """The weight of the continuity penalty."""
        return self._weight

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self._prev = None
        return self.env.reset(seed=seed, options=options)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        taken = np.asarray(action, dtype=np.float64)
        if taken.shape != self._low.shape:
            raise ValueError(f"action must have shape {self._low.shape}, got {taken.shape}.")
        if not np.isfinite(taken).all():
            raise ValueError("action contains NaN or inf.")
        penalty = (
            0.0
            if self._prev is None
            else continuity_cost(np.stack([self._prev, taken]), self._low, self._high)
        )
        self._prev = taken.copy()
        obs, reward, terminated, truncated, info = self.env.step(action)
        primary = float(reward)
        weighted = self._weight * penalty
        info = {**info, "reward_primary": primary, "reward_penalty": weighted}
        return obs, primary - weighted, terminated, truncated, info


def _time_limit_steps(env: gym.Env[Any, Any]) -> int | None:
    spec = env.spec
    if spec is not None and spec.max_episode_steps is not None:
        return int(spec.max_episode_steps)
    inner: gym.Env[Any, Any] = env
    while isinstance(inner, gym.Wrapper):
        if isinstance(inner, gym.wrappers.TimeLimit):
            return int(inner._max_episode_steps)
        inner = inner.env
    return None


class TimeFeature(
    gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray], gym.utils.RecordConstructorArgs
):
    """Appends the remaining time ``1 - t / max_steps`` to the observation, like sb3_contrib's wrapper.

    ``t`` counts the steps since reset, so the feature is 1.0 at reset and ``1 - t / max_steps``
    after ``t`` steps; it is clipped at 0 should an episode outlast ``max_steps``, so it always lies
    in ``[0, 1]``, the bounds of the added dim.  With ``test_mode`` the feature stays 1.0 (sb3_contrib's
    option for evaluating without time information).

    ``max_steps`` defaults to the env's horizon: ``env.spec.max_episode_steps``, else the limit of a
    ``TimeLimit`` wrapper found in the wrapper chain.  (An explicit ``max_steps`` wins; sb3_contrib
    prefers the spec.)  Raises ValueError when neither is available, for a ``max_steps`` that is not a
    positive integer, a ``test_mode`` that is not a bool, or an observation space that is not a 1-D Box.
    """

    def __init__(
        self, env: gym.Env[Any, Any], *, max_steps: int | None = None, test_mode: bool = False
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, max_steps=max_steps, test_mode=test_mode)
        gym.Wrapper.__init__(self, env)
        obs = _flat_box("observation", env.observation_space, bounded=False)
        if max_steps is None:
            max_steps = _time_limit_steps(env)
            if max_steps is None:
                raise ValueError(
                    "max_steps was not given and the env has no horizon (no env.spec.max_episode_steps and "
                    "no TimeLimit wrapper): pass time_feature,max_steps=N."
                )
        if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}.")
        if not isinstance(test_mode, bool | np.bool_):
            raise ValueError(f"test_mode must be a bool, got {test_mode!r}.")
        self._max_steps = int(max_steps)
        self._test_mode = bool(test_mode)
        self._obs_shape = obs.shape
        self._t = 0
        self.observation_space = gym.spaces.Box(
            low=np.append(obs.low, 0.0).astype(np.float32),
            high=np.append(obs.high, 1.0).astype(np.float32),
            dtype=np.float32,
        )

    @property
    def max_steps(self) -> int:
        """The horizon the feature counts down over."""
        return self._max_steps

    @property
    def test_mode(self) -> bool:
        """Whether the feature is held at 1.0."""
        return self._test_mode

    def _obs(self, obs: Any) -> np.ndarray:
        feature = 1.0 if self._test_mode else max(0.0, 1.0 - self._t / self._max_steps)
        arr = np.asarray(obs, dtype=np.float32).reshape(self._obs_shape)
        return np.append(arr, np.float32(feature))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self._t = 0
        obs, info = self.env.reset(seed=seed, options=options)
        return self._obs(obs), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        self._t += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._obs(obs), reward, terminated, truncated, info


#: Wrapper name -> factory ``factory(env, **keys)``; the keyword-only parameters are the spec's keys.
WRAPPERS: Mapping[str, Callable[..., gym.Env[Any, Any]]] = {
    "history": HistoryObservation,
    "continuity_penalty": ContinuityPenalty,
    "time_feature": TimeFeature,
}


def _keys(factory: Callable[..., Any]) -> tuple[list[str], list[str]]:
    """(all keys, required keys) of a factory: its keyword-only parameters."""
    params = [p for p in inspect.signature(factory).parameters.values() if p.kind is p.KEYWORD_ONLY]
    return [p.name for p in params], [p.name for p in params if p.default is inspect.Parameter.empty]


def _parse_value(spec: str, key: str, text: str) -> SpecValue:
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        raise EnvSpecError(
            f"wrapper {spec!r}: value {text!r} for {key} is not an int, a float or a bool (true/false)"
        ) from None


def parse_wrapper_spec(spec: str) -> tuple[str, dict[str, SpecValue]]:
    """Split ``name,key=value,...`` into a registered name and its typed keys, checked by :data:`WRAPPERS`.

    Raises :class:`~steady_actor.envs.build.EnvSpecError` for an empty name or item, an item without
    ``=``, a repeated key, a value that is not bool/int/float, an unknown wrapper name (listing the
    known ones) or key (listing the valid ones), or a missing required key.
    """
    if not isinstance(spec, str):
        raise EnvSpecError(f"a wrapper spec must be a string, got {type(spec).__name__}")
    name, *items = (part.strip() for part in spec.split(","))
    if name not in WRAPPERS:
        known = ", ".join(sorted(WRAPPERS))
        raise EnvSpecError(
            f"unknown wrapper {name!r} in {spec!r}; known wrappers: {known} "
            "(or a module:Class path), as name or name,key=value,..."
        )
    valid, required = _keys(WRAPPERS[name])
    values: dict[str, SpecValue] = {}
    for item in items:
        key, sep, text = (s.strip() for s in item.partition("="))
        if not sep or not key or not text:
            raise EnvSpecError(f"wrapper {spec!r}: expected key=value after the name, got {item!r}")
        if key not in valid:
            listed = ", ".join(valid) if valid else "none"
            raise EnvSpecError(f"wrapper {name!r} takes no key {key!r}; valid keys: {listed}")
        if key in values:
            raise EnvSpecError(f"wrapper {spec!r}: key {key!r} is given twice")
        values[key] = _parse_value(spec, key, text)
    missing = [k for k in required if k not in values]
    if missing:
        example = ",".join(f"{k}=VALUE" for k in missing)
        raise EnvSpecError(f"wrapper {name!r} needs {', '.join(missing)}: write {name},{example}")
    return name, values


def make_named_wrapper(env: gym.Env[Any, Any], spec: str) -> gym.Env[Any, Any]:
    """Wrap ``env`` with the registered wrapper that ``spec`` names (see :func:`parse_wrapper_spec`).

    A ValueError from the wrapper itself (a bad value, an unsuitable space) is re-raised as
    :class:`~steady_actor.envs.build.EnvSpecError` with the spec in the message.
    """
    name, values = parse_wrapper_spec(spec)
    try:
        return WRAPPERS[name](env, **values)
    except EnvSpecError:
        raise
    except ValueError as error:
        raise EnvSpecError(f"wrapper {spec!r}: {error}") from None
