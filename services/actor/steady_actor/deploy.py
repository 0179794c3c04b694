"""`steady-actor --policy FILE --deterministic --env ENV`: run a trained policy on the robot with numpy
alone: no learner, no network, no torch (issue 16).

FILE is a deployable policy (`steady_shared.policy_file`: `steady export RUN --format numpy`, or the
run folder's `checkpoint/policies/v{version}.steady`). Each step takes the policy's deterministic
action (SB3's `predict(obs, deterministic=True)`: `rescale(tanh(mu))` for SAC and TD3, the mean,
clipped or squashed, for PPO and A2C; through the run's frozen observation normalization when it had
one) at `--control-hz` (0: as fast as the env goes), for `--max-episodes` episodes (default 1) or
`--max-steps` steps, and prints each episode's return and length, and the achieved rate. The env must
have the policy's spaces (refused otherwise, naming both). SIGINT or SIGTERM ends after the current
step. Exit 0; 2 for a file, env or flag that cannot be used.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from steady_shared.policies.sac_actor import SACActorPolicy
from steady_shared.policy_file import PolicyFile, PolicyFileError
from steady_shared.protocol.messages import BoxSpace
from steady_shared.signals import stop_event

from steady_actor.control.timing import RateKeeper
from steady_actor.control.weights import build_policy
from steady_actor.envs.build import make_env
from steady_actor.envs.errors import EnvSpecError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="steady-actor --policy", description="Run a deployable policy with numpy alone (no learner)."
    )
    parser.add_argument("--policy", type=Path, required=True, help="A .steady policy file (steady export).")
    parser.add_argument(
        "--deterministic",
        action="store_true",
        help="Act with the policy's mean (required: no learner, no noise).",
    )
    parser.add_argument("--env", required=True, help="A gymnasium id, or module:factory for your own robot.")
    parser.add_argument("--env-kwargs", default="{}", help="JSON object passed to gym.make or the factory.")
    parser.add_argument("--wrapper", action="append", default=[], metavar="MODULE:CLASS")
    parser.add_argument("--env-import", action="append", default=[], metavar="MODULE")
    parser.add_argument("--control-hz", type=float, default=0.0, help="Control rate (0: as fast as the env).")
    parser.add_argument("--max-episodes", type=int, default=1, help="Episodes to run (0: until stopped).")
    parser.add_argument("--max-steps", type=int, default=0, help="Steps to run at most (0: no limit).")
    parser.add_argument("--seed", type=int, default=0, help="Seeds the env's first reset.")
    parser.add_argument("--summary-file", type=Path, default=None, help="Write a JSON summary here at exit.")
    return parser


def check_spaces(policy_file: PolicyFile, env: Any) -> None:
    """ValueError unless the env's spaces are the policy's (bounds included)."""
    for role, want in (("observation", policy_file.observation_space), ("action", policy_file.action_space)):
        space = getattr(env, f"{role}_space")
        got = BoxSpace.of(space.low, space.high)
        if got != want:
            raise ValueError(
                f"the env's {role} space {list(got.shape)} is not the policy's {list(want.shape)} "
                "(bounds included): run it on the env it was trained on"
            )


def run(args: argparse.Namespace, env: Any, policy_file: PolicyFile, stop: threading.Event) -> dict[str, Any]:
    ready = build_policy(
        policy_file.weights,
        policy_file.algorithm,
        policy_file.action_space.low,
        policy_file.action_space.high,
        obs_dim=policy_file.observation_space.shape[0],
        action_dim=policy_file.action_space.shape[0],
    )
    policy, normalize = ready.policy, ready.normalizer
    act = policy.deterministic_action if isinstance(policy, SACActorPolicy) else policy.predict_deterministic
    rate = RateKeeper(args.control_hz)
    episodes: list[dict[str, float]] = []
    steps = 0
    started = time.perf_counter()
    obs, _ = env.reset(seed=args.seed)
    episode_return, length = 0.0, 0
    while not stop.is_set():
        rate.wait()
        x = np.asarray(obs, dtype=np.float32)
        action = act(normalize(x) if normalize is not None else x)
        obs, reward, terminated, truncated, _ = env.step(action)
        episode_return += float(reward)
        length += 1
        steps += 1
        if terminated or truncated:
            episodes.append({"return": episode_return, "length": length})
            print(f"episode {len(episodes)}: return {episode_return:.2f}, {length} steps", flush=True)
            if args.max_episodes and len(episodes) >= args.max_episodes:
                break
            obs, _ = env.reset()
            rate.restart()
            episode_return, length = 0.0, 0
        if args.max_steps and steps >= args.max_steps:
            break
    wall = time.perf_counter() - started
    summary = {
        "policy": str(args.policy),
        "algorithm": policy_file.algorithm,
        "weights_version": policy_file.weights.version,
        "weights_timesteps": policy_file.weights.num_timesteps,
        "episodes": episodes,
        "steps": steps,
        "achieved_hz": steps / wall if wall > 0 else 0.0,
        "overruns": rate.overruns,
        "heavy_modules_loaded": sorted({"torch", "stable_baselines3"} & set(sys.modules)),
    }
    mean = np.mean([e["return"] for e in episodes]) if episodes else float("nan")
    print(
        f"{len(episodes)} episode(s), mean return {mean:.2f}, "
        f"{steps} steps at {summary['achieved_hz']:.1f} Hz "
        f"(weights version {policy_file.weights.version}, {policy_file.weights.num_timesteps} steps trained)",
        flush=True,
    )
    return summary


def main(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.deterministic:
        parser.error("--policy runs the policy's deterministic action only: add --deterministic")
    for flag, value in (("--max-episodes", args.max_episodes), ("--max-steps", args.max_steps)):
        if value < 0:
            parser.error(f"{flag} must be >= 0, got {value}")
    try:
        policy_file = PolicyFile.read(args.policy)
        kwargs = json.loads(args.env_kwargs)
        if not isinstance(kwargs, dict):
            raise ValueError("--env-kwargs must be a JSON object")
        env = make_env(args.env, kwargs=kwargs, wrappers=args.wrapper, imports=args.env_import)
    except (PolicyFileError, ValueError, EnvSpecError) as error:
        parser.error(str(error))
    try:
        check_spaces(policy_file, env)
        summary = run(args, env, policy_file, stop_event())
    except ValueError as error:
        print(f"steady-actor: {error}", file=sys.stderr)
        return 2
    finally:
        env.close()
    if args.summary_file:
        args.summary_file.write_text(json.dumps(summary, indent=2))
    return 0
