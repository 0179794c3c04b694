"""`steady-actor`: run one actor (one robot, or one simulator standing in for it)."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from steady_shared.params.run import add_run_arguments
from steady_shared.protocol.messages import (
    ON_POLICY_ALGORITHMS,
    ROLES,
    SCHEMA_VERSION,
    ActorHello,
    BoxSpace,
)
from steady_shared.signals import stop_event
from steady_shared.zenoh.security import CA_FILE
from steady_shared.zenoh.session import (
    add_zenoh_arguments,
    close_session,
    open_session,
    zenoh_settings_from_args,
)

from steady_actor.control.realtime import RealtimeError, RealtimeSettings
from steady_actor.control.rollout_loop import RolloutLoop
from steady_actor.control.sac_loop import SWAP_POINTS, ControlLoop, LoopSettings
from steady_actor.envs.build import make_env
from steady_actor.envs.errors import EnvSpecError
from steady_actor.intervention.source import InterventionSource, make_source
from steady_actor.intervention.source import close as close_source
from steady_actor.recorder import EpisodeRecorder
from steady_actor.transport.link import ActorLink, HelloRefused, StoppedWaiting
from steady_actor.transport.spool_dir import SpoolError
from steady_actor.video import EvaluationVideos

log = logging.getLogger("steady_actor")

HEAVY_MODULES = {"torch", "stable_baselines3", "fastapi", "sqlalchemy"}
"""Never imported on the robot; the summary lists any that were (it must stay empty)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="steady-actor",
        description="Run one Steady actor. (`steady-actor --policy FILE --deterministic --env ENV` runs a "
        "trained policy with no learner: see steady-actor --policy FILE --help.)",
    )
    parser.add_argument("--run-id", required=True, help="The run to join.")
    parser.add_argument("--actor-id", required=True, help="This actor's name, unique in the run.")
    parser.add_argument("--env", required=True, help="A gymnasium id, or module:factory for your own robot.")
    parser.add_argument("--env-kwargs", default="{}", help="JSON object passed to gym.make or the factory.")
    parser.add_argument(
        "--wrapper",
        action="append",
        default=[],
        metavar="MODULE:CLASS",
        help="Wrap the env (repeatable, applied in order).",
    )
    parser.add_argument(
        "--env-import",
        action="append",
        default=[],
        metavar="MODULE",
        help="Import a module first (one that registers envs).",
    )
    parser.add_argument("--seed", type=int, default=0, help="Seeds the env, warm-up actions and the noise.")
    parser.add_argument(
        "--noise-seed", type=int, default=None, help="Seed of the noise stream (default --seed)."
    )
    parser.add_argument(
        "--role",
        choices=sorted(ROLES),
        default="train",
        help="train: explore and send transitions; eval: only evaluate the run's weights.",
    )
    parser.add_argument(
        "--exploration",
        default="auto",
        help="The exploration strategy this actor expects; auto (default) follows the run's.",
    )
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--flush-interval-s", type=float, default=0.05)
    parser.add_argument(
        "--queue-capacity",
        type=int,
        default=4096,
        help="Batches held until the learner acknowledges them (the oldest is dropped beyond this).",
    )
    parser.add_argument(
        "--spool-max-mb", type=float, default=256.0, help="Bytes of held batches, at most (MiB)."
    )
    parser.add_argument(
        "--spool-dir",
        type=Path,
        default=None,
        help="Also keep held batches on disk here: a restart with the same dir resends the unacknowledged.",
    )
    parser.add_argument(
        "--spool-fsync", action="store_true", help="fsync every spooled batch (survives a power cut)."
    )
    parser.add_argument(
        "--ack-timeout-s",
        type=float,
        default=2.0,
        help="Resend unacknowledged batches when no acknowledgement came for this long.",
    )
    parser.add_argument("--swap-at", choices=SWAP_POINTS, default="resample")
    parser.add_argument(
        "--sde-sample-freq", type=int, default=None, help="Override the run's noise interval."
    )
    parser.add_argument("--max-steps", type=int, default=0)
    parser.add_argument("--max-episodes", type=int, default=0)
    parser.add_argument(
        "--eval-episodes", type=int, default=5, help="Episodes of each --eval-every-episodes evaluation."
    )
    parser.add_argument(
        "--eval-every-steps",
        type=int,
        default=None,
        help="Override the run's evaluation interval (run steps; the run's comes with the learner's reply).",
    )
    parser.add_argument(
        "--eval-between-episodes",
        action="store_true",
        help="Also run the run's step-based evaluations between this actor's training episodes.",
    )
    parser.add_argument("--hello-timeout-s", type=float, default=120.0)
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="1..99",
        help="Run the control loop with SCHED_FIFO at this priority (needs CAP_SYS_NICE).",
    )
    parser.add_argument("--cpu", type=int, default=None, help="Pin the control-loop thread to this CPU.")
    parser.add_argument("--summary-file", type=Path, default=None, help="Write a JSON summary here at exit.")
    parser.add_argument(
        "--intervene",
        metavar="SOURCE",
        default=None,
        help="Let a human (or a script) command the robot instead of the policy: 'terminal' (type actions "
        "on standard input) or MODULE:NAME of a function (obs, step) -> action or None "
        "(docs/interventions.md).",
    )
    parser.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="DIR",
        help="Write every episode to a Minari dataset in DIR (appended to when it exists): observations, "
        "actions, rewards, terminations and the intervened steps (the [record] extra).",
    )
    parser.add_argument(
        "--video-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="Render the evaluation episodes to MP4 files in DIR (an env with rgb_array rendering; "
        "the [video] extra).",
    )
    add_run_arguments(parser, "actor")
    add_registration_arguments(parser)
    add_zenoh_arguments(parser)
    return parser


def add_registration_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of joining through the api: where, with which token, and what this robot allows."""
    group = parser.add_argument_group("registration (steady_actor.register, steady_actor.allowlist)")
    group.add_argument("--api-url", help="Join through the api: ask it for this actor's assignment.")
    group.add_argument(
        "--token", help="The robot token (visible in `ps`: prefer STEADY_TOKEN or --token-file)."
    )
    group.add_argument("--token-file", type=Path, help="Read the robot token from this file.")
    group.add_argument(
        "--api-ca",
        default=os.environ.get("STEADY_API_CA") or None,
        help="The CA that signed an https api's certificate (default $STEADY_API_CA, else the Zenoh "
        "security folder's ca.pem, else the system's CAs).",
    )
    for kind, what in (
        ("env", "MODULE:FACTORY env"),
        ("import", "env import"),
        ("wrapper", "MODULE:CLASS wrapper"),
    ):
        group.add_argument(
            f"--allow-{kind}", action="append", default=[], help=f"Let an assignment use this {what}."
        )
    group.add_argument("--allow-file", type=Path, help="A JSON allow-list {envs, imports, wrappers}.")


def _token(known: argparse.Namespace) -> str | None:
    if known.token_file is not None:
        try:
            token = known.token_file.read_text().strip()
        except OSError as error:
            raise SystemExit(f"steady-actor: cannot read --token-file {known.token_file}: {error}") from None
        if not token:
            raise SystemExit(f"steady-actor: --token-file {known.token_file} is empty")
        return token
    if known.token:
        print(
            "steady-actor: warning: --token is visible to every user of this machine (ps); "
            "use STEADY_TOKEN or --token-file",
            file=sys.stderr,
        )
        return str(known.token)
    return os.environ.get("STEADY_TOKEN") or None


@dataclass(frozen=True)
class ApiJoin:
    """How this actor joins through the api (`--api-url`): where, with which token and CA."""

    api_url: str
    token: str
    run_id: str
    actor_id: str | None
    role: str
    ca_file: str | None
    secured: bool
    allow: argparse.Namespace

    def report_refusal(self, actor_id: str, reason: str) -> None:
        """Tell the api this robot refuses its assignment (best effort; see register.report_refusal)."""
        from steady_actor.register import report_refusal, tls_context

        try:
            context = tls_context(self.api_url, self.ca_file, secured=self.secured)
        except ValueError:
            return
        report_refusal(self.api_url, self.token, self.run_id, actor_id, reason, context)


def api_join(argv: list[str]) -> tuple[ApiJoin | None, list[str]]:
    """The registration flags of `argv` (None without --api-url) and the other arguments; SystemExit
    when --api-url comes without a token or a run id."""
    pre = argparse.ArgumentParser(add_help=False)
    add_registration_arguments(pre)
    pre.add_argument("--run-id")
    pre.add_argument("--actor-id")
    pre.add_argument("--role", choices=sorted(ROLES), default="train")
    known, rest = pre.parse_known_args(argv)
    if not known.api_url:
        return None, argv
    security = argparse.ArgumentParser(add_help=False)
    security.add_argument("--zenoh-security", default=os.environ.get("STEADY_ZENOH_SECURITY") or None)
    folder = security.parse_known_args(rest)[0].zenoh_security
    ca_file = known.api_ca
    if ca_file is None and folder is not None and (Path(folder) / CA_FILE).is_file():
        ca_file = str(Path(folder) / CA_FILE)
    token = _token(known)
    if not token or not known.run_id:
        raise SystemExit("steady-actor: --api-url needs a token (STEADY_TOKEN, --token-file) and --run-id")
    join = ApiJoin(
        known.api_url, token, known.run_id, known.actor_id, known.role, ca_file, folder is not None, known
    )
    return join, rest


def registration_argv(argv: list[str], joined: tuple[ApiJoin | None, list[str]] | None = None) -> list[str]:
    """`--api-url URL --run-id R` (token from STEADY_TOKEN, --token-file or --token; `--role eval` to
    join as the run's evaluation actor): ask the api for this actor's assignment, check it against
    this robot's allow-list, and return the steady-actor arguments it gives followed by the caller's
    own (which therefore take precedence). A refused assignment (also reported to the api), or a
    registration the api refuses for good (RegistrationError.retry false), exits 2 with the reason;
    an api out of reach exits 1. `joined`: `api_join(argv)`, when the caller has it already."""
    join, rest = joined if joined is not None else api_join(argv)
    if join is None:
        return argv
    from steady_actor.allowlist import AllowList, AssignmentRefused
    from steady_actor.register import RegistrationError, assignment_args

    known = join.allow
    try:
        allow = AllowList.gather(
            envs=known.allow_env,
            imports=known.allow_import,
            wrappers=known.allow_wrapper,
            file=known.allow_file,
        )
        assigned = assignment_args(
            join.api_url,
            join.token,
            join.run_id,
            actor_id=join.actor_id,
            allow=allow,
            role=join.role,
            ca_file=join.ca_file,
            secured=join.secured,
        )
    except AssignmentRefused as error:
        print(f"steady-actor: this robot refuses the assignment: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    except RegistrationError as error:
        if not error.retry:  # refused for good (token, run state, slots): exit 2, like a refusal here
            print(f"steady-actor: registration with {join.api_url} refused: {error}", file=sys.stderr)
            raise SystemExit(2) from None
        raise SystemExit(f"steady-actor: registration with {join.api_url} failed: {error}") from None
    except (OSError, ValueError) as error:
        raise SystemExit(f"steady-actor: registration with {join.api_url} failed: {error}") from None
    return [*assigned, *rest]


def render_fps(env: Any, control_hz: float) -> float:
    """Frames per second of the evaluation videos: the env's render_fps, else the control rate, else 30."""
    fps = env.metadata.get("render_fps") if isinstance(getattr(env, "metadata", None), dict) else None
    if isinstance(fps, int | float) and fps > 0:
        return float(fps)
    return control_hz if control_hz > 0 else 30.0


def check_link_args(args: argparse.Namespace) -> None:
    """Raise ValueError naming the first delivery or handshake flag out of range."""
    positive = {
        "--queue-capacity": args.queue_capacity,
        "--spool-max-mb": args.spool_max_mb,
        "--ack-timeout-s": args.ack_timeout_s,
        "--hello-timeout-s": args.hello_timeout_s,
    }
    for flag, value in positive.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{flag} must be a finite number > 0, got {value}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("--policy", "--teleop") or a.startswith("--policy=") for a in argv):  # no learner
        from steady_actor import deploy

        return deploy.main(argv)
    parser = build_parser()
    joined = api_join(argv)
    join = joined[0]
    args = parser.parse_args(registration_argv(argv, joined))
    logging.basicConfig(
        level=logging.INFO, format=f"%(asctime)s actor {args.actor_id} %(levelname)s %(message)s"
    )
    try:
        env_kwargs = json.loads(args.env_kwargs)
        if not isinstance(env_kwargs, dict):
            raise ValueError("--env-kwargs must be a JSON object")
        loop_settings = LoopSettings(
            control_hz=args.control_hz,
            batch_size=args.batch_size,
            flush_interval_s=args.flush_interval_s,
            swap_at=args.swap_at,
            sde_sample_freq=args.sde_sample_freq,
            max_steps=args.max_steps,
            max_episodes=args.max_episodes,
            eval_every_episodes=args.eval_every_episodes,
            eval_episodes=args.eval_episodes,
            role=args.role,
            eval_between_episodes=args.eval_between_episodes,
            eval_every_steps=args.eval_every_steps,
            noise_seed=args.noise_seed,
            sync_at_reset=args.sync_at_reset,
            sync_timeout_s=args.sync_timeout_s,
            seed=args.seed,
            realtime=RealtimeSettings(priority=args.rt_priority, cpu=args.cpu),
            barrier=args.barrier,
        )
        check_link_args(args)
        zenoh_settings = zenoh_settings_from_args(args)
        if args.video_dir and ":" not in args.env:  # a gymnasium id renders frames when asked to
            env_kwargs.setdefault("render_mode", "rgb_array")
        env = make_env(args.env, kwargs=env_kwargs, wrappers=args.wrapper, imports=args.env_import)
        box: Any = env.action_space  # a Box: make_env refuses any other action space
        intervention = make_source(args.intervene, box.low, box.high) if args.intervene else None
        recorder = EpisodeRecorder(args.record, env, args.actor_id) if args.record else None
        video = (
            EvaluationVideos(args.video_dir, args.actor_id, render_fps(env, args.control_hz))
            if args.video_dir
            else None
        )
    except (ValueError, EnvSpecError) as error:
        if join is not None:  # the api assigned what this robot cannot run: the run must hear why
            join.report_refusal(args.actor_id, f"this robot cannot run its assignment: {error}")
        parser.error(str(error))
    stop = stop_event()
    try:
        summary = run_actor(args, env, loop_settings, zenoh_settings, stop, intervention, recorder, video)
    except HelloRefused as error:
        log.error("the learner refused this actor: %s", error)
        return 2
    except StoppedWaiting as error:
        log.warning("%s: nothing was sent", error)
        return 0
    except TimeoutError as error:
        log.error("%s", error)
        return 3
    except RealtimeError as error:
        log.error("%s", error)
        return 4
    except SpoolError as error:
        log.error("%s", error)
        return 5
    finally:
        if intervention is not None:
            close_source(intervention)
        if recorder is not None:
            recorder.close()
        if video is not None:
            video.close()
        env.close()
    if recorder is not None:
        summary.update(recorded_episodes=recorder.episodes_written, record_errors=recorder.write_errors)
    if video is not None:
        summary.update(videos=video.written, video_errors=video.write_errors)
    if args.summary_file:
        args.summary_file.write_text(json.dumps(summary, indent=2))
    return 0


def run_actor(
    args: argparse.Namespace,
    env: Any,
    loop_settings: LoopSettings,
    zenoh_settings: Any,
    stop: threading.Event,
    intervention: InterventionSource | None = None,
    recorder: EpisodeRecorder | None = None,
    video: EvaluationVideos | None = None,
) -> dict[str, Any]:
    obs_space, act_space = env.observation_space, env.action_space
    hello = ActorHello(
        run_id=args.run_id,
        actor_id=args.actor_id,
        observation_space=BoxSpace.of(obs_space.low, obs_space.high),
        action_space=BoxSpace.of(act_space.low, act_space.high),
        control_hz=float(args.control_hz),
        exploration=args.exploration,
        sde_sample_freq=args.sde_sample_freq if args.sde_sample_freq is not None else 0,
        seed=args.noise_seed if args.noise_seed is not None else args.seed,
        role=args.role,
        protocol=SCHEMA_VERSION,  # rollouts (4), training credit (5), fresh commands (6), interventions (7)
    )
    session = open_session(zenoh_settings)
    try:
        link = ActorLink(
            session,
            hello,
            queue_capacity=args.queue_capacity,
            action_low=np.asarray(act_space.low, dtype=np.float32),
            action_high=np.asarray(act_space.high, dtype=np.float32),
            spool_max_bytes=int(args.spool_max_mb * 1024 * 1024),
            spool_dir=args.spool_dir,
            spool_fsync=args.spool_fsync,
            ack_timeout_s=args.ack_timeout_s,
        )
        try:
            reply = link.handshake(args.hello_timeout_s, stop, where=zenoh_settings.describe())
            log.info("joined run %s (learner weights version %d)", args.run_id, reply.weights_version)
            link.start()
            link.fetch_latest_weights(timeout_s=2.0)
            needs_weights = reply.use_sde_at_warmup or reply.learning_starts == 0 or args.role == "eval"
            if needs_weights and not link.wait_for_weights(args.hello_timeout_s, stop):
                if stop.is_set():
                    raise StoppedWaiting("stopped while waiting for the learner's first weights")
                raise TimeoutError("no weights arrived from the learner")
            loop: ControlLoop | RolloutLoop
            try:
                if reply.algorithm in ON_POLICY_ALGORITHMS:
                    loop = RolloutLoop(env, link, reply, loop_settings, stop, intervention, recorder, video)
                else:
                    loop = ControlLoop(env, link, reply, loop_settings, stop, intervention, recorder, video)
            except ValueError as error:
                if reply.algorithm in ON_POLICY_ALGORITHMS:
                    raise HelloRefused(f"cannot join this {reply.algorithm} run: {error}") from None
                raise HelloRefused(
                    f"cannot run the run's exploration {reply.exploration!r}: {error}"
                ) from None
            summary = loop.run()
        finally:
            link.close()
            if report := link.exit_report():
                print(f"steady-actor: WARNING: {report}", file=sys.stderr, flush=True)
        summary.update(link.stats())  # after close: includes what the final flush sent
        summary["heavy_modules_loaded"] = sorted(HEAVY_MODULES & set(sys.modules))
        return summary
    finally:
        close_session(session)


if __name__ == "__main__":
    sys.exit(main())
