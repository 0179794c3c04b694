"""Worker process of the on-policy benchmarks (`_on_policy_jobs.py` runs it): `train` trains the plain
SB3 baseline, `eval` evaluates a saved PPO/A2C zip (SB3's or Steady's) deterministically. Each prints
one JSON line."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import no_sb3_log_folder
from _zoo import make_env
from _zoo_on_policy import normalize_kwargs, sb3_kwargs


def _algo_class(name: str) -> Any:
    from stable_baselines3 import A2C, PPO

    return {"ppo": PPO, "a2c": A2C}[name]


def train(args: argparse.Namespace) -> None:
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    torch.set_num_threads(1)
    entry = json.loads(args.entry)
    vec_cls = SubprocVecEnv if args.vec == "subproc" else DummyVecEnv
    venv = make_vec_env(
        lambda: make_env(args.env), n_envs=int(entry["n_envs"]), seed=args.seed, vec_env_cls=vec_cls
    )
    normalize = normalize_kwargs(entry)
    if normalize is not None:
        venv = VecNormalize(venv, **normalize)
    started = time.perf_counter()
    model = _algo_class(args.algo)(
        "MlpPolicy", venv, seed=args.seed, device="cpu", verbose=0, **sb3_kwargs(entry)
    )
    no_sb3_log_folder(model)
    model.learn(total_timesteps=int(entry["n_timesteps"]))
    wall = time.perf_counter() - started
    model.save(args.model)
    if isinstance(venv, VecNormalize):
        venv.save(args.stats)
    venv.close()
    print(
        json.dumps(
            {"wall_s": wall, "num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates)}
        )
    )


def _steady_stats(path: str, venv: Any) -> Any:
    """A frozen VecNormalize with the observation statistics Steady's learner shipped with its final
    weights (`frozen` in its checkpoint's normalization.json: what the robots normalize with)."""
    from stable_baselines3.common.vec_env import VecNormalize

    state = json.loads(Path(path).read_text())
    settings = state["settings"]
    if state["frozen"] is None:  # the run normalized rewards only
        return venv
    wrapped = VecNormalize(
        venv,
        training=False,
        norm_obs=True,
        norm_reward=False,
        clip_obs=float(settings["clip_obs"]),
        epsilon=float(settings["epsilon"]),
    )
    wrapped.obs_rms.mean = np.asarray(state["frozen"]["mean"], dtype=np.float64)
    wrapped.obs_rms.var = np.asarray(state["frozen"]["var"], dtype=np.float64)
    return wrapped


def evaluate(args: argparse.Namespace) -> None:
    import torch
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    from steady_shared.continuity import ContinuityMeter

    torch.set_num_threads(1)
    model = _algo_class(args.algo).load(args.model, device="cpu")
    env = make_env(args.env)
    low, high = env.action_space.low.astype(np.float32), env.action_space.high.astype(np.float32)
    venv: Any = DummyVecEnv([lambda: Monitor(env)])
    if args.stats and args.stats.endswith(".pkl"):
        venv = VecNormalize.load(args.stats, venv)
        venv.training, venv.norm_reward = False, False
    elif args.stats:
        venv = _steady_stats(args.stats, venv)
    venv.seed(args.seed)
    returns: list[float] = []
    costs: list[float] = []
    obs = venv.reset()
    meter = ContinuityMeter(low, high)
    while len(returns) < args.episodes:
        action, _ = model.predict(obs, deterministic=True)
        clipped = np.clip(action, low, high)
        meter.update(clipped[0].astype(np.float32))
        obs, _, dones, infos = venv.step(clipped)
        if dones[0]:
            returns.append(float(infos[0]["episode"]["r"]))
            costs.append(meter.value)
            meter.reset()
    print(json.dumps({"returns": returns, "continuity_cost": float(np.mean(costs))}))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("what", choices=("train", "eval"))
    parser.add_argument("--algo", choices=("ppo", "a2c"), required=True)
    parser.add_argument("--env", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--entry")
    parser.add_argument("--model", required=True)
    parser.add_argument("--stats", default=None)
    parser.add_argument("--vec", choices=("dummy", "subproc"), default="dummy")
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    {"train": train, "eval": evaluate}[args.what](args)


if __name__ == "__main__":
    main()
