"""RL Zoo hyperparameters for the plain-SB3 baselines, read from the same file steady-learner reads.

The conversion from a Zoo entry to `stable_baselines3.SAC` keyword arguments is written here on
purpose rather than borrowed from `steady_learner.common.params`: a baseline that shared the learner's
parsing would also share its bugs. It does what the RL Zoo does for the keys the benchmarks use:
`policy` and `n_timesteps` are not SAC arguments, `train_freq: [n, unit]` becomes a tuple, and a
`policy_kwargs` string such as `"dict(log_std_init=-3, net_arch=[400, 300])"` becomes a dict (parsed
with `ast`, literals only, where the Zoo calls `eval`).
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

import yaml
from _common import BENCH

ZOO_FILE = BENCH / "configs" / "zoo_sac.yml"
ZOO_TD3_FILE = BENCH / "configs" / "td3_zoo.yml"


def load_entry(env_id: str, path: Path = ZOO_FILE) -> dict[str, Any]:
    """The Zoo entry for `env_id` in `path` (a mapping keyed by env id)."""
    loaded = yaml.safe_load(path.read_text()) or {}
    if env_id not in loaded:
        raise KeyError(f"{path} has no entry for {env_id!r} (it has {', '.join(loaded)})")
    return dict(loaded[env_id])


def _policy_kwargs(value: Any) -> dict[str, Any]:
    if isinstance(value, dict):
        return dict(value)
    tree = ast.parse(str(value).strip(), mode="eval").body
    if isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict":
        return {kw.arg: ast.literal_eval(kw.value) for kw in tree.keywords if kw.arg}
    raise ValueError(f"policy_kwargs: expected dict(...) or a mapping, got {value!r}")


def sb3_kwargs(entry: dict[str, Any], env: Any = None) -> dict[str, Any]:
    """Keyword arguments for `SAC("MlpPolicy", env, **kwargs)` (or TD3's) from a Zoo entry (overrides
    applied); `noise_type: normal` with `noise_std` becomes a NormalActionNoise sized for `env`'s
    actions, as the Zoo's ExperimentManager builds it."""
    kwargs = {k: v for k, v in entry.items() if k not in ("policy", "n_timesteps", "noise_type", "noise_std")}
    if entry.get("noise_type") is not None:
        import numpy as np
        from stable_baselines3.common.noise import NormalActionNoise

        if entry["noise_type"] != "normal" or env is None:
            raise ValueError(f"only noise_type normal with an env is built here, got {entry['noise_type']!r}")
        n = int(env.action_space.shape[0])
        sigma = float(entry.get("noise_std", 0.1))
        kwargs["action_noise"] = NormalActionNoise(mean=np.zeros(n), sigma=sigma * np.ones(n))
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = (int(kwargs["train_freq"][0]), str(kwargs["train_freq"][1]))
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = _policy_kwargs(kwargs["policy_kwargs"])
    if "learning_rate" in kwargs:  # a number, or the Zoo's lin_<x>: SB3's linear schedule from x
        from steady_learner.common.params import sb3_schedule

        rate = kwargs["learning_rate"]
        kwargs["learning_rate"] = sb3_schedule(rate if isinstance(rate, str) else float(rate))
    return kwargs


def make_env(env_id: str) -> Any:
    """`gym.make(env_id)`, importing pybullet_envs_gymnasium first for the Bullet envs."""
    import gymnasium as gym

    if "Bullet" in env_id:
        import pybullet_envs_gymnasium  # noqa: F401 - registers the Bullet envs

    return gym.make(env_id)


def spaces_env(obs_dim: int, act_dim: int) -> Any:
    """A gymnasium env with only a Box(-inf, inf, obs_dim) observation and a Box(-1, 1, act_dim) action
    (HalfCheetah's shapes by default elsewhere), for building SAC models without a simulator."""
    import gymnasium as gym
    import numpy as np

    class SpacesEnv(gym.Env[np.ndarray, np.ndarray]):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

        def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
            super().reset(seed=seed)
            return np.zeros(obs_dim, dtype=np.float32), {}

        def step(self, action: np.ndarray) -> Any:
            return np.zeros(obs_dim, dtype=np.float32), 0.0, False, False, {}

    return SpacesEnv()
