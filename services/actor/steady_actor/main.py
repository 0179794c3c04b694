"""`steady-actor`: run one actor (one robot, or one simulator standing in for it)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
from steady_shared.messages import ActorHello, BoxSpace
from steady_shared.session import add_zenoh_arguments, open_session, zenoh_settings_from_args
from steady_shared.signals import stop_event

from .envs import EnvSpecError, make_env
from .link import ActorLink, HelloRefused
from .loop import SWAP_POINTS, ControlLoop, LoopSettings
from .realtime import RealtimeError, RealtimeSettings

log = logging.getLogger("steady_actor")

HEAVY_MODULES = {"torch", "stable_baselines3", "fastapi", "sqlalchemy"}
"""Never imported on the robot; the summary lists any that were (it must stay empty)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="steady-actor", description="Run one Steady actor.")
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
    parser.add_argument(
        "--control-hz", type=float, default=0.0, help="Control rate; 0 = as fast as possible."
    )
    parser.add_argument("--seed", type=int, default=0, help="Seeds the env, warm-up actions and gSDE noise.")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--flush-interval-s", type=float, default=0.05)
    parser.add_argument(
        "--queue-capacity", type=int, default=4096, help="Batches held while the link is slow."
    )
    parser.add_argument("--swap-at", choices=SWAP_POINTS, default="resample")
    parser.add_argument(
        "--sde-sample-freq", type=int, default=None, help="Override the run's noise interval."
    )
    parser.add_argument("--max-steps", type=int, default=0)
    parser.add_argument("--max-episodes", type=int, default=0)
    parser.add_argument("--eval-every-episodes", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument(
        "--sync-at-reset",
        action="store_true",
        help="Wait at each episode end for weights trained on this actor's data.",
    )
    parser.add_argument("--sync-timeout-s", type=float, default=60.0)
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
    add_zenoh_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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
            sync_at_reset=args.sync_at_reset,
            sync_timeout_s=args.sync_timeout_s,
            seed=args.seed,
            realtime=RealtimeSettings(priority=args.rt_priority, cpu=args.cpu),
        )
        zenoh_settings = zenoh_settings_from_args(args)
        env = make_env(args.env, kwargs=env_kwargs, wrappers=args.wrapper, imports=args.env_import)
    except (ValueError, EnvSpecError) as error:
        parser.error(str(error))
    stop = stop_event()
    try:
        summary = run_actor(args, env, loop_settings, zenoh_settings, stop)
    except HelloRefused as error:
        log.error("the learner refused this actor: %s", error)
        return 2
    except TimeoutError as error:
        log.error("%s", error)
        return 3
    except RealtimeError as error:
        log.error("%s", error)
        return 4
    finally:
        env.close()
    if args.summary_file:
        args.summary_file.write_text(json.dumps(summary, indent=2))
    return 0


def run_actor(
    args: argparse.Namespace,
    env: Any,
    loop_settings: LoopSettings,
    zenoh_settings: Any,
    stop: threading.Event,
) -> dict[str, Any]:
    obs_space, act_space = env.observation_space, env.action_space
    hello = ActorHello(
        run_id=args.run_id,
        actor_id=args.actor_id,
        observation_space=BoxSpace.of(obs_space.low, obs_space.high),
        action_space=BoxSpace.of(act_space.low, act_space.high),
        control_hz=float(args.control_hz),
        exploration="gsde",
        sde_sample_freq=args.sde_sample_freq if args.sde_sample_freq is not None else 0,
        seed=args.seed,
    )
    session = open_session(zenoh_settings)
    try:
        link = ActorLink(
            session,
            hello,
            queue_capacity=args.queue_capacity,
            action_low=np.asarray(act_space.low, dtype=np.float32),
            action_high=np.asarray(act_space.high, dtype=np.float32),
        )
        try:
            reply = link.handshake(args.hello_timeout_s)
            log.info("joined run %s (learner weights version %d)", args.run_id, reply.weights_version)
            link.start()
            link.fetch_latest_weights(timeout_s=2.0)
            needs_weights = reply.use_sde_at_warmup or reply.learning_starts == 0
            if needs_weights and not link.wait_for_weights(args.hello_timeout_s):
                raise TimeoutError("no weights arrived from the learner")
            loop = ControlLoop(env, link, reply, loop_settings, stop)
            summary = loop.run()
        finally:
            link.close()
        summary.update(link.stats())  # after close: includes what the final flush sent
        summary["heavy_modules_loaded"] = sorted(HEAVY_MODULES & set(sys.modules))
        return summary
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
