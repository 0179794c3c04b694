"""`steady-local`: one learner and N actors on this machine, over an embedded Zenoh peer on loopback.

The learner listens on 127.0.0.1:PORT; actors and the launcher's progress view connect to it. No Zenoh
router, no multicast scouting. Ctrl-C stops the actors, then the learner (which checkpoints), and
leaves no process behind.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import signal
import sys
import time
from pathlib import Path
from typing import Any

from steady_shared.exploration.strategies import add_exploration_arguments
from steady_shared.params.by_algorithm import from_zoo
from steady_shared.params.run import ON_POLICY, Role, add_run_arguments, options_for, run_values
from steady_shared.params.sac import HyperparamError, ZooParams
from steady_shared.params.zoo_file import load_raw
from steady_shared.policy_file import SUFFIX as POLICY_SUFFIX
from steady_shared.ports import free_port
from steady_shared.protocol.messages import is_valid_id
from steady_shared.signals import stop_event
from steady_shared.zenoh.session import ZenohSettings, open_session

from steady_launcher.processes import Child, start, stop_all, tail
from steady_launcher.progress_view import ProgressView
from steady_launcher.with_api import run_with_api
from steady_launcher.workers import worker_count

log = logging.getLogger("steady_launcher")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="steady-local", description=__doc__.splitlines()[0] if __doc__ else ""
    )
    parser.add_argument("--env", default="Pendulum-v1", help="Gymnasium id or module:factory.")
    add_run_arguments(parser, "launcher")
    parser.add_argument("--run-id", default=None, help="Default: {env}__{seed}__{time}.")
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"))
    parser.add_argument(
        "--hyperparams", default=None, metavar="YAML", help="RL Zoo style hyperparameter file."
    )
    parser.add_argument(
        "--hyperparams-entry", default=None, help="Entry of that file to use (default: --env)."
    )
    parser.add_argument("-p", "--param", action="append", default=[], metavar="KEY=VALUE")
    add_exploration_arguments(parser)
    parser.add_argument(
        "--wrapper",
        action="append",
        default=[],
        metavar="SPEC",
        help="Env wrapper for every actor (repeatable).",
    )
    parser.add_argument(
        "--intervene",
        default=None,
        metavar="MODULE:NAME",
        help="actor-0 lets this function (obs, step) -> action or None command its robot instead of the "
        "policy (a scripted person; steady_actor.intervention.experts has some). To type actions "
        "yourself, run steady-actor --intervene terminal in a terminal of its own.",
    )
    parser.add_argument(
        "--demos",
        default=None,
        metavar="PATH",
        help="SAC/TD3: learn from this Minari dataset too (a folder, steady-actor --record's, or the id of "
        "one in the local Minari root; docs/demonstrations.md).",
    )
    parser.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="DIR",
        help="Every training actor writes its episodes to a Minari dataset in DIR/ACTOR "
        "(steady-actor --record).",
    )
    parser.add_argument(
        "--eval-videos",
        action="store_true",
        help="With --eval-every-steps: the evaluation actor renders its episodes to MP4 in RUN_DIR/videos "
        "(the api serves them; steady-actor --video-dir).",
    )
    parser.add_argument("--port", type=int, default=0, help="Loopback port for the learner (0: pick one).")
    parser.add_argument("--torch-threads", type=int, default=1)
    parser.add_argument(
        "--no-spool",
        action="store_true",
        help="Actors hold unacknowledged batches in memory only (default: also in RUN_DIR/spool/ACTOR).",
    )
    parser.add_argument("--quiet", action="store_true", help="No live progress lines.")
    parser.add_argument(
        "--api",
        action="store_true",
        help="Run through the control plane: start steady-api, create and start the run over REST, "
        "and start each actor with only the api URL, a robot token and the run id.",
    )
    parser.add_argument("--api-port", type=int, default=0, help="The api's loopback port (0: pick one).")
    parser.add_argument(
        "--keep-api",
        action="store_true",
        help="With --api, keep the api (and its dashboard) up after the run.",
    )
    return parser


def run_params(args: argparse.Namespace) -> ZooParams:
    """The run's hyperparameters as the learner will read them (the YAML entry, then -p, then the
    budget), checked with `--algo`'s rules before anything starts; HyperparamError names a bad key."""
    overrides = [*args.param, *([f"n_timesteps={args.total_timesteps}"] if args.total_timesteps else [])]
    raw = load_raw(args.hyperparams, overrides, args.hyperparams_entry or args.env)
    return from_zoo(args.algo, raw)


def flags(**values: object) -> list[str]:
    """`--name value` pairs for a child's command line (underscores become dashes)."""
    return [part for name, value in values.items() for part in (f"--{name.replace('_', '-')}", str(value))]


def passed_on(args: argparse.Namespace, to: Role) -> dict[str, list[str]]:
    """The run options steady-local and the child `to` both take: the child's flag -> its part of the
    child's command line, with the launcher's value (a switch only when on)."""
    values = run_values(args, "launcher")
    parts: dict[str, list[str]] = {}
    for declared in options_for("launcher"):
        if to in declared.roles():
            flag, value = declared.flag(to), values[declared.name]
            parts[flag] = ([flag] if value else []) if declared.kind is bool else [flag, str(value)]
    return parts


def learner_command(args: argparse.Namespace, run_id: str, run_dir: Path, endpoint: str) -> list[str]:
    command = flags(run_id=run_id, run_dir=run_dir, zenoh_listen=endpoint, torch_threads=args.torch_threads)
    for part in passed_on(args, "learner").values():  # --algo, --train-mode, --seed, --eval-every-steps, ...
        command += part
    if args.hyperparams:
        command += flags(hyperparams=args.hyperparams, env_id=args.hyperparams_entry or args.env)
    if args.demos:
        command += ["--demos", args.demos]
    for override in args.param:
        command += ["-p", override]
    if args.algo in ON_POLICY:  # the learner waits for this many workers' rollouts each round
        command += ["-p", f"n_envs={args.actors}"]
    if args.total_timesteps:
        command += ["-p", f"n_timesteps={args.total_timesteps}"]
    if args.exploration:
        command += ["--exploration", args.exploration]
    for param in args.exploration_param:
        command += ["-e", param]
    return command


def actor_command(
    args: argparse.Namespace, run_id: str, run_dir: Path, endpoint: str, index: int, role: str = "train"
) -> list[str]:
    actor_id = f"actor-{index}" if role == "train" else f"eval-{index}"
    command = flags(
        role=role,
        run_id=run_id,
        actor_id=actor_id,
        env=args.env,
        zenoh_connect=endpoint,
        zenoh_listen="tcp/127.0.0.1:0",
        seed=args.seed * 1000 + index + 1 + (500 if role == "eval" else 0),
        summary_file=run_dir / f"{actor_id}.json",
    )
    # --control-hz, --eval-every-episodes, and for training actors --sync-at-reset, --sync-timeout-s
    for flag, part in passed_on(args, "actor").items():
        if role == "train" or flag not in ("--sync-at-reset", "--sync-timeout-s"):
            command += part
    for wrapper in args.wrapper:
        command += ["--wrapper", wrapper]
    if role == "train" and not args.no_spool:
        command += ["--spool-dir", str(spool_dir(run_dir, actor_id))]
    if role == "train" and index == 0 and args.intervene:
        command += ["--intervene", args.intervene]
    if role == "train" and args.record:
        command += ["--record", str(args.record / actor_id)]
    if role == "eval" and args.eval_videos:
        command += ["--video-dir", str(run_dir / "videos")]
    return command


def spool_dir(run_dir: Path, actor_id: str) -> Path:
    """Where an actor of a local run keeps the batches the learner has not acknowledged yet."""
    return run_dir / "spool" / actor_id


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.actors is not None and args.actors < 1:
        parser.error("--actors must be >= 1")
    if args.run_id is not None and not is_valid_id(args.run_id):
        parser.error(f"--run-id {args.run_id!r}: 1 to 64 letters, digits, '_', '.' and '-' (not only dots)")
    if args.eval_videos and not args.eval_every_steps:
        parser.error("--eval-videos needs --eval-every-steps N (the evaluation actor renders its episodes)")
    if args.api and args.demos:
        parser.error(
            "--demos with --api: the api takes demonstrations by name from its demos folder "
            "(STEADY_DEMOS_DIR; the run spec's demos); without --api, --demos takes any path"
        )
    if args.intervene is not None and ":" not in args.intervene:
        parser.error(
            f"--intervene {args.intervene!r}: expected MODULE:NAME (the actors' output goes to their logs, "
            "so type actions with steady-actor --intervene terminal in a terminal of its own)"
        )
    try:
        params = run_params(args)
    except HyperparamError as error:
        parser.error(f"hyperparameters for {args.algo}: {error}")
    args.actors, why = worker_count(args, params)
    if args.algo in ON_POLICY:
        print(f"{args.algo}: {args.actors} worker(s) ({why})", flush=True)
    run_id = args.run_id or f"{args.env.replace(':', '.').replace('/', '.')}__{args.seed}__{int(time.time())}"
    run_dir = args.runs_dir / run_id
    endpoint = f"tcp/127.0.0.1:{args.port or free_port()}"
    interrupt = stop_event()  # before any child starts: none may be orphaned
    if args.api:
        code, api_run_dir = run_with_api(args, run_id, interrupt, free_port)
        if code in (0, 130):
            print_summary(api_run_dir, code == 130, env_flags(args))
        return code
    exploration = args.exploration or ("gsde" if params.use_sde else "gaussian")
    print(
        f"run {run_id}: learner + {args.actors} actor(s) on {args.env}, {args.algo} with {exploration} "
        f"exploration, outputs in {run_dir}",
        flush=True,
    )
    logs = run_dir / "processes"
    learner = start("learner", "steady_learner.main", learner_command(args, run_id, run_dir, endpoint), logs)
    actors = [
        start(f"actor-{i}", "steady_actor.main", actor_command(args, run_id, run_dir, endpoint, i), logs)
        for i in range(args.actors)
    ]
    if args.eval_every_steps:
        actors.append(
            start(
                "eval-0", "steady_actor.main", actor_command(args, run_id, run_dir, endpoint, 0, "eval"), logs
            )
        )
    session = open_session(ZenohSettings(connect=(endpoint,), listen=("tcp/127.0.0.1:0",)))
    view = ProgressView(session, run_id)
    failed: Child | None = None
    try:
        last_line = 0.0
        while not interrupt.is_set() and learner.returncode is None:
            failed = next((c for c in actors if c.returncode not in (None, 0)), None)
            if failed is not None:
                break
            if not args.quiet and time.monotonic() - last_line >= 2.0:
                print(view.line(), flush=True)
                last_line = time.monotonic()
            time.sleep(0.1)
    finally:
        view.close()
        session.close()
        stop_all([actors, [learner]], timeout_s=30.0)
    if failed is not None:
        print(
            f"{failed.name} exited with code {failed.returncode}:\n{tail(failed.log_path)}", file=sys.stderr
        )
        return 1
    if learner.returncode not in (0, -signal.SIGINT):
        print(f"learner exited with code {learner.returncode}:\n{tail(learner.log_path)}", file=sys.stderr)
        return 1
    print_summary(run_dir, interrupt.is_set(), env_flags(args))
    return 130 if interrupt.is_set() else 0


def env_flags(args: argparse.Namespace) -> str:
    """`--env ENV` and the run's `--wrapper`s, as a person would type them again."""
    return " ".join(
        shlex.quote(part)
        for part in ["--env", args.env, *(x for w in args.wrapper for x in ("--wrapper", w))]
    )


def print_summary(run_dir: Path, interrupted: bool, env_args: str = "--env ENV") -> None:
    """The closing lines; `env_args`: the steady-actor flags that make the run's env (for the
    deployable policy's command)."""
    summary_path = run_dir / "summary.json"
    if not summary_path.exists():
        print(f"no learner summary in {run_dir}", file=sys.stderr)
        return
    learner: dict[str, Any] = json.loads(summary_path.read_text())
    counters = learner.get("counters", {})
    print("stopped by Ctrl-C" if interrupted else "training budget done")
    exploration = learner.get("exploration") or {}
    if exploration:
        params = ", ".join(f"{k}={v}" for k, v in (exploration.get("params") or {}).items())
        print(f"exploration: {exploration.get('name')}" + (f" ({params})" if params else ""))
    print(
        f"learner: {learner['num_timesteps']} steps, {learner['n_updates']} gradient steps, "
        f"{learner['episodes']} episodes, weights v{learner['weights_version']}, "
        f"lost {counters.get('transport/lost', 0)}, duplicates {counters.get('transport/duplicates', 0)}, "
        f"rejected {counters.get('transport/rejected', 0)}, {learner['wall_s']:.0f} s"
    )
    metrics = learner.get("metrics", {})
    smoothness = learner.get("smoothness", {})
    for kind in ("train", "eval"):
        means = smoothness.get(kind, {})
        if means.get("episodes"):
            print(
                f"{kind} episodes: {means['episodes']}, mean return {means['episode_return']:.1f}, "
                f"continuity cost {means['continuity_cost']:.2f}, "
                f"mean |delta a| {means['mean_abs_action_diff']:.3f}"
            )
    bound = metrics.get("lead/max_lead_steps", 0)
    most = metrics.get("lead/max_steps", 0)
    waited = metrics.get("lead/actor_wait_s", 0.0)
    if not bound:
        lead = "actors never waited for training (max_lead_steps 0)"
    elif (
        waited == 0 and most > bound
    ):  # real-time actors keep their rate: the bound holds only free-running ones
        lead = (
            f"actors never waited for training (at most {most:.0f} steps ahead of it; max_lead_steps "
            f"{bound:.0f} holds back only actors without a control rate)"
        )
    else:
        lead = (
            f"actors waited {waited:.1f} s for training (at most {most:.0f} steps ahead, bound {bound:.0f})"
        )
    if learner.get("algorithm", "sac") not in ON_POLICY:
        scheduled = metrics.get("train/scheduled_updates_per_step", 0.0)
        print(
            f"updates per env step {metrics.get('train/updates_per_step', 0.0):.3f} "
            f"(the hyperparameters' schedule: {scheduled:.3f}); {lead}"
        )
    if metrics.get("rollout/cut_episodes"):
        print(
            f"{metrics['rollout/cut_episodes']:.0f} training episode(s) cut short by the stop, a pause or an "
            "estop: kept out of the returns"
        )
    if counters.get("interventions/steps"):
        print(
            f"interventions: {counters['interventions/steps']} stored step(s) commanded instead of the "
            f"policy; intervention rate {metrics.get('rollout/intervention_rate', 0.0):.1%} of the steps of "
            f"the recent training episodes (up to 100), "
            f"{metrics.get('rollout/intervention_rate_last10', 0.0):.1%} of the last 10"
        )
    for evaluation in learner.get("evaluations", [])[-3:]:
        print(
            f"evaluation at {evaluation['num_timesteps']} steps: return {evaluation['mean_return']:.1f} "
            f"+/- {evaluation['std_return']:.1f} ({evaluation['episodes']} episodes)"
        )
    if "rollout/ep_rew_last10" in metrics:
        print(
            f"last 10 complete training episodes: return {metrics['rollout/ep_rew_last10']:.1f}, "
            f"continuity cost {metrics['rollout/continuity_cost_last10']:.2f}"
        )
    final = learner.get("final_evaluation")
    if final is not None and final.get("complete"):
        print(
            f"final evaluation (deterministic, weights v{final['weights_version']} at "
            f"{final['num_timesteps']} steps): return {final['mean_return']:.1f} "
            f"+/- {final['std_return']:.1f} over {final['episodes']} episodes, "
            f"continuity cost {final['mean_continuity_cost']:.2f}"
        )
    elif final is not None:
        print(f"final evaluation: not done ({final.get('why', '?')})")
    for actor_file in sorted([*run_dir.glob("actor-*.json"), *run_dir.glob("eval-*.json")]):
        actor = json.loads(actor_file.read_text())
        if actor.get("role") == "eval":
            print(f"{actor_file.stem}: {actor['evaluations_run']} evaluations")
            continue
        print(
            f"{actor_file.stem}: {actor['steps_total']} steps, {actor['episodes']} episodes, "
            f"{actor.get('exploration', '?')} exploration, sent {actor['sent_transitions']} transitions "
            f"(acknowledged {actor.get('acked_transitions', 0)}, "
            f"pending {actor.get('pending_transitions', 0)}, dropped {actor.get('dropped_transitions', 0)}), "
            f"dropped batches {actor['dropped_batches']}"
            + (
                f", {actor['intervened_steps']} steps commanded by {actor.get('intervention')}"
                if actor.get("intervened_steps")
                else ""
            )
        )
    print(f"checkpoint: {learner['checkpoint']}")
    policies = sorted(
        (run_dir / "checkpoint" / "policies").glob(f"v*{POLICY_SUFFIX}"), key=lambda p: int(p.stem[1:] or 0)
    )
    if policies:
        print(
            f"deployable policy: {policies[-1]} (run it with numpy alone: steady-actor --policy "
            f"{policies[-1]} --deterministic {env_args}; docs/policy-export.md)"
        )


if __name__ == "__main__":
    sys.exit(main())
