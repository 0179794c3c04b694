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

FILE may also be the ONNX form (`steady export RUN --format onnx`, a `.onnx` file): ONNX Runtime runs
it (the robot's `onnx` extra, `pip install 'steady-actor[onnx]'`); its input must be the env's
observation size and its output the action size (an ONNX file carries no bounds to check).

`--intervene SOURCE` lets a person (or a script) command the robot instead of the policy at any step
(docs/interventions.md), and `--record DIR` writes every episode to a Minari dataset
(docs/demonstrations.md). `steady-actor --teleop --intervene SOURCE --record DIR --env ENV` records
teleoperated demonstrations with no policy at all: the robot holds its safe action whenever the
source commands nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from steady_shared.policies.sac_actor import SACActorPolicy
from steady_shared.policy_file import PolicyFile, PolicyFileError
from steady_shared.protocol.messages import BoxSpace
from steady_shared.signals import stop_event

from steady_actor.control.safety import safe_action
from steady_actor.control.timing import RateKeeper
from steady_actor.control.weights import build_policy
from steady_actor.envs.build import make_env
from steady_actor.envs.errors import EnvSpecError
from steady_actor.intervention.source import InterventionSource, checked_command, make_source
from steady_actor.intervention.source import close as close_source
from steady_actor.recorder import EpisodeRecorder


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="steady-actor --policy", description="Run a deployable policy with numpy alone (no learner)."
    )
    parser.add_argument("--policy", type=Path, default=None, help="A .steady policy file (steady export).")
    parser.add_argument(
        "--teleop",
        action="store_true",
        help="No policy: the --intervene source commands the robot (the safe action when it gives none).",
    )
    parser.add_argument("--intervene", metavar="SOURCE", default=None, help="terminal or MODULE:NAME.")
    parser.add_argument(
        "--record", type=Path, default=None, metavar="DIR", help="Record to a Minari dataset."
    )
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


def onnx_actor(path: Path, env: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The action of the ONNX policy at `path` (ValueError: no ONNX Runtime, an unreadable file, or
    input and output sizes that are not the env's)."""
    try:
        import onnxruntime
    except ImportError:
        raise ValueError("an .onnx policy needs ONNX Runtime: pip install 'steady-actor[onnx]'") from None
    try:
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as error:
        raise ValueError(f"{path}: not an ONNX model ONNX Runtime can run ({error})") from None
    inputs, outputs = session.get_inputs(), session.get_outputs()
    want = (env.observation_space.shape[0], env.action_space.shape[0])
    got = (inputs[0].shape[-1], outputs[0].shape[-1]) if len(inputs) == 1 and len(outputs) == 1 else None
    if got != want:
        raise ValueError(
            f"{path}: its input and output sizes are {got}, the env's (observation, action) {want}"
        )
    name, output = inputs[0].name, outputs[0].name
    return lambda x: session.run([output], {name: x.reshape(1, -1)})[0][0]


def policy_actor(policy_file: PolicyFile) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic action of the file's policy, through its observation normalization."""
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
    return (lambda x: act(normalize(x))) if normalize is not None else act


def run(
    args: argparse.Namespace,
    env: Any,
    act: Callable[[np.ndarray], np.ndarray],
    stop: threading.Event,
    intervention: InterventionSource | None = None,
    recorder: EpisodeRecorder | None = None,
) -> dict[str, Any]:
    """Episodes with `act` (the policy, or the safe action in teleoperation), each step first offered
    to `intervention`; every episode to `recorder`."""
    box = env.action_space
    low, high = np.asarray(box.low, np.float32), np.asarray(box.high, np.float32)
    rate = RateKeeper(args.control_hz)
    episodes: list[dict[str, float]] = []
    steps = intervened_steps = 0
    started = time.perf_counter()
    obs, _ = env.reset(seed=args.seed)
    if recorder is not None:
        recorder.begin(np.asarray(obs, np.float32), deterministic=True, seed=args.seed)
    episode_return, length = 0.0, 0
    while not stop.is_set():
        rate.wait()
        x = np.asarray(obs, dtype=np.float32)
        command = intervention.action(x, length) if intervention is not None else None
        if command is not None:
            action = checked_command(command, low, high)
            intervened_steps += 1
        else:
            action = act(x)
        obs, reward, terminated, truncated, _ = env.step(action)
        if recorder is not None:
            recorder.step(
                action,
                float(reward),
                np.asarray(obs, np.float32),
                bool(terminated),
                bool(truncated),
                intervened=command is not None,
            )
        episode_return += float(reward)
        length += 1
        steps += 1
        if terminated or truncated:
            episodes.append({"return": episode_return, "length": length})
            print(f"episode {len(episodes)}: return {episode_return:.2f}, {length} steps", flush=True)
            if recorder is not None:
                recorder.end(cut=False)
            if args.max_episodes and len(episodes) >= args.max_episodes:
                break
            obs, _ = env.reset()
            if recorder is not None:
                recorder.begin(np.asarray(obs, np.float32), deterministic=True)
            rate.restart()
            episode_return, length = 0.0, 0
        if args.max_steps and steps >= args.max_steps:
            break
    if recorder is not None:
        recorder.end(cut=True)  # an episode stopped midway is kept, truncated
    wall = time.perf_counter() - started
    summary = {
        "episodes": episodes,
        "steps": steps,
        "intervened_steps": intervened_steps,
        "achieved_hz": steps / wall if wall > 0 else 0.0,
        "overruns": rate.overruns,
        "heavy_modules_loaded": sorted({"torch", "stable_baselines3"} & set(sys.modules)),
    }
    mean = np.mean([e["return"] for e in episodes]) if episodes else float("nan")
    print(
        f"{len(episodes)} episode(s), mean return {mean:.2f}, "
        f"{steps} steps at {summary['achieved_hz']:.1f} Hz"
        + (f", {intervened_steps} commanded by the intervention source" if intervention is not None else ""),
        flush=True,
    )
    return summary


def main(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.teleop:
        if args.policy is not None or not args.intervene:
            parser.error(
                "--teleop takes an --intervene source and no --policy (the source commands the robot)"
            )
    elif args.policy is None:
        parser.error("--policy FILE is required (or --teleop with an --intervene source)")
    elif not args.deterministic:
        parser.error("--policy runs the policy's deterministic action only: add --deterministic")
    for flag, value in (("--max-episodes", args.max_episodes), ("--max-steps", args.max_steps)):
        if value < 0:
            parser.error(f"{flag} must be >= 0, got {value}")
    try:
        given: Path | None = args.policy
        onnx = given if given is not None and given.suffix == ".onnx" else None
        policy_file = PolicyFile.read(given) if given is not None and onnx is None else None
        kwargs = json.loads(args.env_kwargs)
        if not isinstance(kwargs, dict):
            raise ValueError("--env-kwargs must be a JSON object")
        env = make_env(args.env, kwargs=kwargs, wrappers=args.wrapper, imports=args.env_import)
        box: Any = env.action_space
        intervention = make_source(args.intervene, box.low, box.high) if args.intervene else None
        recorder = (
            EpisodeRecorder(args.record, env, "teleop" if args.teleop else "deployed")
            if args.record
            else None
        )
    except (PolicyFileError, ValueError, EnvSpecError) as error:
        parser.error(str(error))
    try:
        if policy_file is not None:
            check_spaces(policy_file, env)
            act = policy_actor(policy_file)
        elif onnx is not None:
            act = onnx_actor(onnx, env)
        else:
            hold = safe_action(env, np.asarray(box.low, np.float32), np.asarray(box.high, np.float32))
            act = lambda x: hold  # noqa: E731 - the safe action whenever the source gives none
        summary = run(args, env, act, stop_event(), intervention, recorder)
    except ValueError as error:
        print(f"steady-actor: {error}", file=sys.stderr)
        return 2
    finally:
        if intervention is not None:
            close_source(intervention)
        if recorder is not None:
            recorder.close()
        env.close()
    if onnx is not None:
        summary.update(policy=str(onnx), format="onnx")
    if policy_file is not None:
        summary.update(
            policy=str(args.policy),
            algorithm=policy_file.algorithm,
            weights_version=policy_file.weights.version,
            weights_timesteps=policy_file.weights.num_timesteps,
        )
    if recorder is not None:
        summary.update(recorded_episodes=recorder.episodes_written, record_errors=recorder.write_errors)
    if args.summary_file:
        args.summary_file.write_text(json.dumps(summary, indent=2))
    return 0
