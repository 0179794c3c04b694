"""The run's options, declared once (torch-free): algorithm, train mode, workers, seed, budget, control
rate, barrier, evaluation, checkpoints and the deadlines. Every entry point derives its own form here:

- the learner's, actor's and launcher's flags: :func:`add_run_arguments` (parser, role) adds the
  options of that role, with their flag names, defaults and help;
- the api's ``RunSpec`` fields (``steady_api.spec``): each field's default, range and description
  (:meth:`RunOption.description`, :attr:`RunOption.low` and :attr:`RunOption.high`; the REST name
  is :attr:`RunOption.api`);
- the CLI's ``steady runs create`` flags: every option the api takes, named ``--<name>``, unset by
  default so that a spec file's value stands (:func:`add_run_arguments` with role ``"cli"``).

An option is a field of one run, the same on every process that takes it; what is one process's own
(network, paths, ports, spools, torch threads, Zenoh, delivery limits) stays in that process's
settings. The hyperparameters (:mod:`steady_shared.params.by_algorithm`) and the exploration strategy
(:mod:`steady_shared.exploration.strategies`) have their own declarations.

A range here is what a run spec accepts. A flag is parsed with the option's type and choices; the
settings it fills (``LearnerSettings``, the actor's ``LoopSettings``) check what their process needs,
naming the field (the learner also takes ``--min-workers 0``: all workers).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

__all__ = [
    "ALGORITHMS",
    "BARRIERS",
    "FINAL_EVAL_EPISODES",
    "LOCAL_WORKERS",
    "MAX_LEAD_STEPS",
    "ON_POLICY",
    "ROLES",
    "ROLLOUT_TIMEOUT_S",
    "RUN_OPTIONS",
    "TRAIN_MODES",
    "WORKERS_MAX",
    "Barrier",
    "Flag",
    "Role",
    "RunOption",
    "TrainMode",
    "add_run_arguments",
    "option",
    "options_for",
    "run_values",
]

ALGORITHMS = ("sac", "td3", "ppo", "a2c")
"""What a run trains: SAC or TD3 off-policy, or PPO / A2C over synchronous rollouts of its workers."""
ON_POLICY = ("ppo", "a2c")
"""Algorithms trained over synchronous rollouts of every worker (the on-policy options apply)."""
TrainMode = Literal["ratio", "episodic"]
TRAIN_MODES: tuple[str, ...] = get_args(TrainMode)
"""SAC's training schedules: ratio (gradient steps per received env step while the robots keep
moving) or episodic (an episode's gradient steps once it ends, the paper's setting)."""
Barrier = Literal["hold", "discard"]
BARRIERS: tuple[str, ...] = get_args(Barrier)
"""What a PPO/A2C worker does while it waits for the next weights: hold (do not step the env) or
discard (keep stepping with the old weights, send nothing)."""
ROLLOUT_TIMEOUT_S = 30.0
"""PPO/A2C: the default straggler deadline of a round, in seconds."""
WORKERS_MAX = 256
"""Most worker slots a run has."""
LOCAL_WORKERS = 2
"""steady-local's workers (actor processes) of a SAC run without --actors."""
FINAL_EVAL_EPISODES = 10
"""Episodes of a run's final deterministic evaluation by default."""
MAX_LEAD_STEPS = 128
"""SAC: the default lead bound (two actor batches of 64: the actor fills one while the learner trains
on the other)."""

Role = Literal["learner", "actor", "launcher", "api", "cli"]
ROLES: tuple[Role, ...] = ("learner", "actor", "launcher", "api", "cli")
"""The entry points: steady-learner, steady-actor, steady-local, the api's RunSpec, `steady runs create`."""

_FLAG_ROLES = ("learner", "actor", "launcher")
"""Roles whose flags an option lists itself; the CLI takes every option the api takes."""
SAME: Any = object()
"""A Flag's default that is the option's own."""


@dataclass(frozen=True)
class Flag:
    """How one process's command line takes an option: the flag (default ``--<name>``), and a default
    or help of its own when that process means something more specific."""

    name: str | None = None
    default: Any = SAME
    help: str | None = None


@dataclass(frozen=True)
class RunOption:
    """One option of a run: its name (the REST field), type, default, range or choices, meaning, and
    the entry points that take it."""

    name: str
    kind: type
    """int, float, str or bool (a bool flag is a switch: given means true)."""
    default: Any
    """The run's default: what a process uses when the option is not given."""
    meaning: str
    choices: tuple[str, ...] | None = None
    low: float | None = None
    high: float | None = None
    api: str | None = None
    """The RunSpec field (``eval.every_steps`` is inside ``eval``); None: not in a run spec."""
    api_optional: bool = False
    """The RunSpec field is null unless given: the process that takes it applies :attr:`default`."""
    flags: Mapping[str, Flag] = field(default_factory=dict)
    """learner, actor and launcher: the flag each takes."""

    def roles(self) -> tuple[Role, ...]:
        """The entry points that take this option."""
        api: tuple[Role, ...] = ("api", "cli") if self.api else ()
        return tuple(role for role in ROLES if role in self.flags) + api

    def flag(self, role: Role) -> str:
        """The command-line flag of `role` (KeyError if that role does not take it)."""
        if role == "cli" and self.api:
            return f"--{self.name.replace('_', '-')}"
        if role not in _FLAG_ROLES or role not in self.flags:
            raise KeyError(f"{role} takes no {self.name}")
        return self.flags[role].name or f"--{self.name.replace('_', '-')}"

    def dest(self, role: Role) -> str:
        """The argparse attribute the flag of `role` fills."""
        return self.flag(role).removeprefix("--").replace("-", "_")

    def flag_default(self, role: Role) -> Any:
        """What the flag of `role` gives when it is left out (the CLI: None, the spec file's value)."""
        if role == "cli":
            return None
        given = self.flags[role].default
        return self.default if given is SAME else given

    def form(self) -> str:
        """The accepted values in words: ``int 1..256``, ``hold | discard``."""
        if self.choices:
            return " | ".join(self.choices)
        if self.kind is bool:
            return "bool"
        bounds = [f"{_number(b)}" for b in (self.low, self.high)]
        if self.low is not None and self.high is not None:
            return f"{self.kind.__name__} {bounds[0]}..{bounds[1]}"
        if self.low is not None:
            return f"{self.kind.__name__} >= {bounds[0]}"
        return self.kind.__name__

    def description(self) -> str:
        """The meaning and the default, as the api's schema shows them (an optional field's null
        is the default of the process that takes the option)."""
        if self.api_optional:
            owner = next(iter(self.flags), "process")
            return f"{self.meaning} Default (null): the {owner}'s, {_number(self.default)}."
        return f"{self.meaning} Default: {_number(self.default)}."


def _number(value: Any) -> Any:
    """A power of ten from 1e6 up written as ``1e10`` (readable in help texts); other values unchanged."""
    if isinstance(value, int) and not isinstance(value, bool) and value >= 10**6:
        digits = str(value)
        if digits.strip("0") == "1":
            return f"1e{len(digits) - 1}"
    return value


RUN_OPTIONS: tuple[RunOption, ...] = (
    RunOption(
        "algorithm",
        str,
        "sac",
        "The algorithm: sac or td3 (off-policy; td3 with use_sde is the paper's TD3 + gSDE), or ppo / "
        "a2c, which train over synchronous rollouts of every worker (n_steps each with one weights "
        "version).",
        choices=ALGORITHMS,
        api="algorithm",
        flags={"learner": Flag("--algo"), "launcher": Flag("--algo")},
    ),
    RunOption(
        "train_mode",
        str,
        "ratio",
        "SAC: ratio (gradient steps per received env step while the robots keep moving) or episodic "
        "(an episode's gradient steps once it ends, the paper's setting).",
        choices=TRAIN_MODES,
        api="train_mode",
        flags={"learner": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "workers",
        int,
        1,
        "Worker slots (one noise stream each). PPO/A2C: the Zoo's n_envs; every round trains on one "
        "rollout per worker.",
        low=1,
        high=WORKERS_MAX,
        api="workers",
        flags={
            "launcher": Flag(
                "--actors",
                default=None,
                help=f"Number of actor processes, one per worker slot (default: {LOCAL_WORKERS}; "
                "ppo/a2c: the hyperparameters' n_envs).",
            )
        },
    ),
    RunOption(
        "shared_noise",
        bool,
        False,
        "Give every slot the same noise seed (slot 0's): one exploration stream for all workers, the "
        "paper's parallel-sampling ablation; false: a distinct seed per slot.",
        api="shared_noise",
    ),
    RunOption(
        "seed",
        int,
        0,
        "The run's seed (the learner's, and the root of every worker's env and noise seeds).",
        low=0,
        high=2**31 - 1,
        api="seed",
        flags={"learner": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "total_timesteps",
        int,
        20_000,
        "The training budget in env steps (the learner's n_timesteps).",
        low=1,
        high=10**10,
        api="total_timesteps",
        flags={
            "launcher": Flag(
                default=None, help="The training budget in env steps (default: the hyperparameters')."
            )
        },
    ),
    RunOption(
        "control_hz",
        float,
        0.0,
        "Each actor's control rate in steps per second; 0: as fast as the env goes.",
        low=0,
        high=10_000,
        api="control_hz",
        flags={"actor": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "sync_at_reset",
        bool,
        False,
        "SAC: at each episode end, actors wait until the learner has trained on all their steps and "
        "published those weights (the paper's episodic protocol).",
        api="sync_at_reset",
        flags={"actor": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "max_lead_steps",
        int,
        MAX_LEAD_STEPS,
        "SAC: how many of its own env steps an actor may take beyond those the learner has trained on "
        "and published weights for. A free-running actor (control_hz 0) waits there, so the run keeps "
        "the hyperparameters' update-to-data ratio whatever the number of actors; a real-time actor "
        "never waits mid-episode: it reports its lead (with sync_at_reset it waits at the next reset "
        "until the learner has trained on all its steps). 0: no limit.",
        low=0,
        high=10**9,
        api="max_lead_steps",
        flags={"learner": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "demo_ratio",
        float,
        0.0,
        "SAC/TD3: the share of each minibatch drawn from the demonstration buffer, which holds the "
        "run's demonstrations (demos) and the transitions a human (or a script) commanded, as "
        "HIL-SERL and RLPD sample (0.5: half and half); both are in the replay buffer too. 0: one "
        "replay buffer. PPO/A2C leave intervened steps out of their losses whatever this is "
        "(docs/interventions.md).",
        low=0,
        high=1,
        api="demo_ratio",
        flags={"learner": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "sync_timeout_s",
        float,
        60.0,
        "With sync_at_reset, the longest an actor waits at reset before going on with older weights.",
        low=0,
        flags={"actor": Flag(), "launcher": Flag(default=600.0)},
    ),
    RunOption(
        "rollout_timeout_s",
        float,
        ROLLOUT_TIMEOUT_S,
        "PPO/A2C: after the first complete rollout of a weights version, the learner waits this long "
        "at most for the others, then trains on those present if at least min_workers (0: wait "
        "forever).",
        low=0,
        high=86_400,
        api="rollout_timeout_s",
        api_optional=True,
        flags={"learner": Flag()},
    ),
    RunOption(
        "min_workers",
        int,
        1,
        "PPO/A2C: fewest rollouts a round trains on at the rollout_timeout_s deadline, at most workers "
        "(1: train on what is there).",
        low=1,
        high=WORKERS_MAX,
        api="min_workers",
        api_optional=True,
        flags={
            "learner": Flag(
                help="PPO/A2C: fewest complete rollouts to train on at the deadline (default 1; 0: all "
                "workers)."
            )
        },
    ),
    RunOption(
        "barrier",
        str,
        "hold",
        "PPO/A2C: what a worker does while it waits for the next weights: hold (do not step the env) "
        "or discard (keep stepping with the old weights, send nothing).",
        choices=BARRIERS,
        api="barrier",
        api_optional=True,
        flags={"actor": Flag()},
    ),
    RunOption(
        "eval_every_steps",
        int,
        0,
        "Deterministic evaluation each time the run passes a multiple of this many steps (0: none).",
        low=0,
        high=10**10,
        api="eval.every_steps",
        flags={
            "learner": Flag(),
            "launcher": Flag(
                help="Deterministic evaluation every N run steps by a dedicated evaluation actor "
                "(default 0: none)."
            ),
        },
    ),
    RunOption(
        "eval_episodes",
        int,
        5,
        "Episodes of each evaluation.",
        low=1,
        high=1000,
        api="eval.episodes",
        flags={"learner": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "final_eval_episodes",
        int,
        FINAL_EVAL_EPISODES,
        "Deterministic episodes of the final evaluation: once the budget is trained on, the actors "
        "(the evaluation actors if any) run this many episodes with the final weights; the result "
        "goes to the summary, summary.json and evaluations.csv (0: none).",
        low=0,
        high=1000,
        api="eval.final_episodes",
        flags={"learner": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "eval_every_episodes",
        int,
        0,
        "Each actor runs deterministic evaluation episodes after every this many of its training "
        "episodes (0: never).",
        low=0,
        flags={"actor": Flag(), "launcher": Flag()},
    ),
    RunOption(
        "checkpoint_every_steps",
        int,
        10_000,
        "Checkpoint the model (and SAC's replay buffer) every this many accepted env steps, and at the end.",
        low=1,
        high=10**10,
        api="checkpoint_every_steps",
        api_optional=True,
        flags={"learner": Flag()},
    ),
)
"""Every run option, in the order the entry points list them."""

_BY_NAME = {o.name: o for o in RUN_OPTIONS}


def option(name: str) -> RunOption:
    """The option called `name` (KeyError naming the known ones otherwise)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no run option {name!r} (known: {', '.join(_BY_NAME)})") from None


def options_for(role: Role) -> tuple[RunOption, ...]:
    """The options `role` takes, in declaration order."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    return tuple(o for o in RUN_OPTIONS if role in o.roles())


def add_run_arguments(parser: argparse.ArgumentParser, role: Role) -> None:
    """Add the flags of the options `role` takes, in a group of their own; a flag's help is its
    meaning and default (the CLI's: the api's default, its flags being unset unless given)."""
    if role == "api":
        raise ValueError("the api takes the run options as RunSpec fields, not flags")
    group = parser.add_argument_group("run options (steady_shared.params.run)")
    for opt in options_for(role):
        given = opt.flags.get(role, Flag())
        default = opt.flag_default(role)
        text = given.help or (
            opt.description() if role == "cli" else f"{opt.meaning} Default: {_number(default)}."
        )
        kwargs: dict[str, Any] = {"default": default, "help": text.replace("%", "%%"), "dest": opt.dest(role)}
        if opt.kind is bool:
            kwargs["action"] = "store_true"
        else:
            kwargs["type"] = opt.kind
            kwargs["choices"] = opt.choices
        group.add_argument(opt.flag(role), **kwargs)


def run_values(args: argparse.Namespace, role: Role) -> dict[str, Any]:
    """The values of `role`'s run options in parsed `args`, by option name."""
    return {opt.name: getattr(args, opt.dest(role)) for opt in options_for(role)}
