"""The learner's settings: where it talks, how it trains, where it writes. Built once in `main()`.

Network and process settings live here; the run's options (algorithm, train mode, seed, deadlines,
evaluation, checkpoints) are declared in `steady_shared.params.run`, which adds their flags; the
experiment's hyperparameters are `SACParams` (or the on-policy params of a PPO / A2C run).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from steady_shared.exploration.strategies import add_exploration_arguments
from steady_shared.params.run import (
    ALGORITHMS,
    FINAL_EVAL_EPISODES,
    MAX_LEAD_STEPS,
    ON_POLICY,
    ROLLOUT_TIMEOUT_S,
    TRAIN_MODES,
    add_run_arguments,
)
from steady_shared.protocol.spaces import RunSpaces
from steady_shared.zenoh.session import ZenohSettings, add_zenoh_arguments, zenoh_settings_from_args

from steady_learner.intake.run_bounds import DEFAULT_OBSERVATION_SLACK, DEFAULT_REWARD_SCALE_FACTOR

DEFAULT_MAX_MESSAGE_BYTES = 1024 * 1024
"""1 MiB: a 64-transition batch of a 376-dim observation (Humanoid) is ~200 KB, of Pendulum ~3 KB."""
DEFAULT_MAX_ABS_VALUE = 1e6


@dataclass(frozen=True)
class LearnerSettings:
    """Everything the learner process needs besides the hyperparameters."""

    run_id: str
    """The run this learner owns; actors of other runs are refused."""
    run_dir: Path
    """Checkpoints, TensorBoard logs, CSV progress and the summary go here."""
    zenoh: ZenohSettings
    algorithm: str = "sac"
    """sac, ppo or a2c (`ALGORITHMS`)."""
    rollout_timeout_s: float = ROLLOUT_TIMEOUT_S
    """PPO/A2C: once the first complete rollout fragment of a weights version is in, wait this long
    at most for the others before training on those present (if at least `min_workers`); 0 waits
    for all of them forever."""
    min_workers: int = 1
    """PPO/A2C: fewest complete fragments a round trains on at the `rollout_timeout_s` deadline
    (0: all the run's workers, i.e. never train without a straggler). The default 1 keeps a fleet
    training when a robot dies or a fragment is dropped: a worker never resends a rollout."""
    train_mode: str = "ratio"
    """ratio: gradient steps per received env step while robots keep moving;
    episodic: all of an episode's gradient steps once it ends (the paper's setting)."""
    updates_per_step: float | None = None
    """Gradient steps per env step; default from the hyperparameters' train_freq and gradient_steps."""
    publish_every_updates: int = 64
    """Publish weights after this many gradient steps (episodic mode also publishes after each episode)."""
    publish_every_s: float = 2.0
    """...or after this many seconds with at least one new gradient step."""
    train_chunk: int = 16
    """Gradient steps per `train()` call, so ingest and publishing interleave with training."""
    max_lead_steps: int = MAX_LEAD_STEPS
    """SAC: each actor's own env steps beyond those trained on and published (`Credit`); 0: no limit."""
    demo_ratio: float = 0.0
    """SAC/TD3: share of each minibatch sampled from the demonstration buffer (0: none)."""
    checkpoint_every_steps: int = 10_000
    """Checkpoint model + replay buffer every this many accepted env steps (and at the end)."""
    log_every_s: float = 5.0
    seed: int | None = 0
    device: str = "cpu"
    torch_threads: int = 0
    """torch intra-op threads; 0 keeps torch's default."""
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    """Largest message the learner reads (larger ones are dropped by Zenoh or refused, counted)."""
    max_abs_observation: float = DEFAULT_MAX_ABS_VALUE
    """A batch with an observation beyond this magnitude is refused (``out_of_bounds``)."""
    max_abs_reward: float = DEFAULT_MAX_ABS_VALUE
    observation_slack: float = DEFAULT_OBSERVATION_SLACK
    """Observations beyond this many range widths outside the observation space's finite bounds are
    refused (`outside_observation_space`; inf: off). steady_learner.intake.run_bounds."""
    reward_scale_factor: float = DEFAULT_REWARD_SCALE_FACTOR
    """After the warm-up, rewards beyond this many times the largest one accepted so far are refused
    (`reward_scale`; inf: off)."""
    """A batch with a reward beyond this magnitude is refused (``out_of_bounds``)."""
    max_abs_action: float = DEFAULT_MAX_ABS_VALUE
    """PPO/A2C: a batch with an action beyond this magnitude is refused (``out_of_bounds``); their
    actions are unclipped samples, so the action space does not bound them. SAC's actions must lie
    in the action space instead."""
    max_actors: int = 256
    """Most distinct actor ids the run admits; later ones are refused with a reason."""
    spaces: RunSpaces | None = None
    """The run's declared observation and action spaces (`--spaces`): a hello announcing others is
    refused. None: the first accepted hello fixes them (logged)."""
    demos: str | None = None
    """SAC/TD3: a Minari dataset (folder or local id) loaded into the replay buffer before training
    (`steady_learner.demos`); None: none."""
    max_pending_queries: int = 64
    """Queries (hellos, latest weights) waiting for the inbox; more are answered "busy" at once."""
    inbox_queue_batches: int = 256
    """Stored batches waiting in memory for the main thread; past them, batches wait in the
    write-ahead log (`max_spilled_batches`)."""
    max_spilled_batches: int = 16_384
    """Stored batches the main thread may lag behind in the write-ahead log (a model build or a
    checkpoint); past them the inbox stops taking from Zenoh (backpressure to the actors)."""
    channel_bytes: int = 64 * 1024 * 1024
    """Zenoh FIFO channel room, in max-size messages (capacity = channel_bytes // max_message_bytes,
    16..1024 messages)."""
    wal_fsync: bool = False
    """fsync the write-ahead log before each acknowledgement (survives a power cut, not just a
    process kill; slower)."""
    resume: bool = True
    """Resume from run_dir's checkpoint if there is one."""
    exit_when_done: bool = True
    """Stop once the budget is collected and its gradient steps are done."""
    drain_timeout_s: float = 10.0
    """After the budget, wait this long at most for actors to stop and deliver what they sent."""
    exploration: str | None = None
    """The run's exploration strategy (steady_shared.exploration.strategies); None: gsde if the
    hyperparameters say use_sde, else gaussian."""
    exploration_params: dict[str, Any] = field(default_factory=dict)
    eval_every_steps: int = 0
    """Deterministic evaluation every this many run steps (0: none), told to actors at hello."""
    eval_episodes: int = 5
    final_eval_episodes: int = FINAL_EVAL_EPISODES
    """Deterministic episodes of the final evaluation, run by the actors with the final weights (0: none)."""
    final_eval_timeout_s: float = 600.0
    """After the budget, wait this long at most for evaluation actors to evaluate the final weights."""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        if self.demos is not None and self.algorithm in ON_POLICY:
            raise ValueError(
                f"demos: {self.algorithm} learns on-policy, from its own rollouts only; demonstrations need "
                "sac or td3"
            )
        if not (0 <= self.rollout_timeout_s < float("inf")):
            raise ValueError(
                f"rollout_timeout_s must be finite and >= 0 (0: wait forever), got {self.rollout_timeout_s}"
            )
        if self.min_workers < 0:
            raise ValueError(f"min_workers must be >= 0 (0: all workers), got {self.min_workers}")
        if self.train_mode not in TRAIN_MODES:
            raise ValueError(f"train_mode must be one of {', '.join(TRAIN_MODES)}, got {self.train_mode!r}")
        if self.updates_per_step is not None and self.updates_per_step <= 0:
            raise ValueError(f"updates_per_step must be > 0, got {self.updates_per_step}")
        for name in (
            "publish_every_updates",
            "train_chunk",
            "checkpoint_every_steps",
            "max_message_bytes",
            "max_actors",
            "max_pending_queries",
            "inbox_queue_batches",
            "channel_bytes",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.final_eval_episodes < 0:
            raise ValueError(f"final_eval_episodes must be >= 0 (0: none), got {self.final_eval_episodes}")
        if not 0.0 <= self.demo_ratio <= 1.0:
            raise ValueError(f"demo_ratio must be in [0, 1], got {self.demo_ratio}")
        if self.max_lead_steps < 0:
            raise ValueError(f"max_lead_steps must be >= 0 (0: no limit), got {self.max_lead_steps}")
        if self.max_spilled_batches < 0:
            raise ValueError(f"max_spilled_batches must be >= 0, got {self.max_spilled_batches}")
        if self.eval_every_steps < 0 or self.eval_episodes < 1:
            raise ValueError(
                f"eval_every_steps must be >= 0 and eval_episodes >= 1, got {self.eval_every_steps} "
                f"and {self.eval_episodes}"
            )
        for name in ("publish_every_s", "log_every_s", "drain_timeout_s", "final_eval_timeout_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("max_abs_observation", "max_abs_reward", "max_abs_action"):
            value = getattr(self, name)
            if not (0 < value < float("inf")):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for name in ("observation_slack", "reward_scale_factor"):
            if not getattr(self, name) > 0:  # inf turns the check off
                raise ValueError(f"{name} must be > 0 (inf: off), got {getattr(self, name)}")

    @property
    def channel_capacity(self) -> int:
        """Messages each Zenoh FIFO channel holds (bounded in bytes by `channel_bytes`)."""
        return max(16, min(1024, self.channel_bytes // self.max_message_bytes))

    @property
    def checkpoint_dir(self) -> Path:
        return self.run_dir / "checkpoint"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="steady-learner",
        description="Train SAC, PPO or A2C with gSDE on transitions streamed by Steady actors.",
    )
    parser.add_argument("--run-id", required=True, help="Run identifier ([A-Za-z0-9_.-], at most 64).")
    parser.add_argument("--run-dir", type=Path, default=None, help="Output folder (default runs/RUN_ID).")
    parser.add_argument(
        "--hyperparams", default=None, metavar="YAML", help="RL Zoo style hyperparameter file."
    )
    parser.add_argument("--env-id", default=None, help="Key to pick in a Zoo file that has several envs.")
    parser.add_argument(
        "-p", "--param", action="append", default=[], metavar="KEY=VALUE", help="Override one hyperparameter."
    )
    add_run_arguments(parser, "learner")
    parser.add_argument("--updates-per-step", type=float, default=None)
    parser.add_argument("--publish-every-updates", type=int, default=64)
    parser.add_argument("--publish-every-s", type=float, default=2.0)
    parser.add_argument("--train-chunk", type=int, default=16)
    parser.add_argument("--log-every-s", type=float, default=5.0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--torch-threads", type=int, default=0)
    parser.add_argument(
        "--max-message-bytes",
        type=int,
        default=DEFAULT_MAX_MESSAGE_BYTES,
        help="Largest message read from actors (default 1 MiB).",
    )
    parser.add_argument(
        "--max-abs-observation",
        type=float,
        default=DEFAULT_MAX_ABS_VALUE,
        help="Refuse batches with an observation beyond this magnitude (default 1e6).",
    )
    parser.add_argument(
        "--max-abs-reward",
        type=float,
        default=DEFAULT_MAX_ABS_VALUE,
        help="Refuse batches with a reward beyond this magnitude (default 1e6).",
    )
    parser.add_argument(
        "--observation-slack",
        type=float,
        default=DEFAULT_OBSERVATION_SLACK,
        help="Refuse observations more than this many range widths outside the observation space's "
        "finite bounds (default 1; inf: off).",
    )
    parser.add_argument(
        "--reward-scale-factor",
        type=float,
        default=DEFAULT_REWARD_SCALE_FACTOR,
        help="After 1,000 transitions, refuse rewards beyond this many times the largest accepted so far "
        "(default 1000; inf: off).",
    )
    parser.add_argument(
        "--max-abs-action",
        type=float,
        default=DEFAULT_MAX_ABS_VALUE,
        help="PPO/A2C: refuse batches with an action beyond this magnitude (default 1e6).",
    )
    parser.add_argument("--max-actors", type=int, default=256, help="Most actor ids the run admits.")
    parser.add_argument(
        "--spaces",
        default=None,
        metavar="JSON|FILE",
        help="The run's observation and action spaces, as JSON or a JSON file (steady_shared.protocol."
        'spaces: {"observation": {"low": -8, "high": 8, "shape": [3]}, "action": {...}}). Hellos that '
        "announce other spaces are refused; without it the first accepted hello fixes them.",
    )
    parser.add_argument(
        "--demos",
        default=None,
        metavar="PATH",
        help="SAC/TD3: a Minari dataset (its folder, or the id of one in the local Minari root; "
        "steady-actor --record writes them) loaded into the replay buffer before training, and into the "
        "demonstration buffer with --demo-ratio (docs/demonstrations.md).",
    )
    parser.add_argument("--max-pending-queries", type=int, default=64)
    parser.add_argument("--inbox-queue-batches", type=int, default=256)
    parser.add_argument(
        "--max-spilled-batches",
        type=int,
        default=16_384,
        help="Batches the main thread may lag behind in the write-ahead log before Zenoh is pushed back.",
    )
    parser.add_argument("--channel-bytes", type=int, default=64 * 1024 * 1024)
    parser.add_argument(
        "--wal-fsync", action="store_true", help="fsync the write-ahead log before acknowledging."
    )
    parser.add_argument("--no-resume", action="store_true", help="Ignore an existing checkpoint.")
    parser.add_argument("--keep-running", action="store_true", help="Do not exit when the budget is done.")
    parser.add_argument(
        "--drain-timeout-s",
        type=float,
        default=10.0,
        help="After the budget, wait this long at most for actors to stop.",
    )
    add_exploration_arguments(parser)
    parser.add_argument("--final-eval-timeout-s", type=float, default=600.0)
    add_zenoh_arguments(parser)
    return parser


def parse_key_values(texts: list[str], what: str) -> dict[str, Any]:
    """`key=value` strings into a dict, each value read as YAML (so 8 is an int, 0.2 a float)."""
    import yaml

    out: dict[str, Any] = {}
    for text in texts:
        key, sep, value = text.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{what} {text!r} must look like key=value")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise ValueError(f"{what} {text!r}: {error}") from None
    return out


def settings_from_args(args: argparse.Namespace) -> LearnerSettings:
    return LearnerSettings(
        run_id=args.run_id,
        run_dir=args.run_dir or Path("runs") / args.run_id,
        zenoh=zenoh_settings_from_args(args),
        algorithm=args.algo,
        rollout_timeout_s=args.rollout_timeout_s,
        min_workers=args.min_workers,
        train_mode=args.train_mode,
        updates_per_step=args.updates_per_step,
        publish_every_updates=args.publish_every_updates,
        publish_every_s=args.publish_every_s,
        train_chunk=args.train_chunk,
        max_lead_steps=args.max_lead_steps,
        demo_ratio=args.demo_ratio,
        checkpoint_every_steps=args.checkpoint_every_steps,
        log_every_s=args.log_every_s,
        seed=args.seed,
        device=args.device,
        torch_threads=args.torch_threads,
        max_message_bytes=args.max_message_bytes,
        max_abs_observation=args.max_abs_observation,
        max_abs_reward=args.max_abs_reward,
        observation_slack=args.observation_slack,
        reward_scale_factor=args.reward_scale_factor,
        max_abs_action=args.max_abs_action,
        max_actors=args.max_actors,
        spaces=None if args.spaces is None else RunSpaces.load(args.spaces),
        demos=args.demos,
        max_pending_queries=args.max_pending_queries,
        inbox_queue_batches=args.inbox_queue_batches,
        max_spilled_batches=args.max_spilled_batches,
        channel_bytes=args.channel_bytes,
        wal_fsync=args.wal_fsync,
        resume=not args.no_resume,
        exit_when_done=not args.keep_running,
        drain_timeout_s=args.drain_timeout_s,
        exploration=args.exploration,
        exploration_params=parse_key_values(args.exploration_param, "exploration parameter"),
        eval_every_steps=args.eval_every_steps,
        eval_episodes=args.eval_episodes,
        final_eval_episodes=args.final_eval_episodes,
        final_eval_timeout_s=args.final_eval_timeout_s,
    )
