"""Every entry point takes exactly the run options `steady_shared.params.run` declares for it, through
the declaration: steady-learner's, steady-actor's and steady-local's flags, the api's RunSpec fields and
`steady runs create`'s flags. A flag or field added by hand to one of them, or a declared option one of
them lost, fails here. Each entry point's own options (network, paths, delivery limits, ...) are listed
below: adding one means adding it to that list, on purpose.

The command lines and the spec the entry points write for each other carry every option they share:
each is parsed back by the receiving entry point's own parser with non-default values."""

from __future__ import annotations

import argparse
import types
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

import annotated_types
import pytest
from steady_actor.control.loop_base import LoopSettings
from steady_actor.main import build_parser as actor_parser
from steady_api.executor import learner_argv
from steady_api.settings import ApiSettings
from steady_api.spec import EvalSpec, RunSpec
from steady_cli.main import build_parser as cli_parser
from steady_cli.main import create_spec
from steady_launcher.main import actor_command, learner_command
from steady_launcher.main import build_parser as launcher_parser
from steady_launcher.with_api import run_spec
from steady_learner.settings import LearnerSettings, settings_from_args
from steady_learner.settings import build_parser as learner_parser
from steady_shared.params.run import RUN_OPTIONS, Role, RunOption, option, options_for, run_values
from steady_shared.zenoh.session import add_zenoh_arguments

GROUP = "run options (steady_shared.params.run)"


def _zenoh_flags() -> set[str]:
    parser = argparse.ArgumentParser(add_help=False)
    add_zenoh_arguments(parser)
    return {flag for action in parser._actions for flag in action.option_strings}


ZENOH = _zenoh_flags()
OWN: dict[str, set[str]] = {
    "learner": {
        *("-h", "--help", "--run-id", "--run-dir", "--hyperparams", "--env-id", "-p", "--param"),
        *("--updates-per-step", "--publish-every-updates", "--publish-every-s", "--train-chunk"),
        *("--log-every-s", "--device", "--torch-threads", "--max-message-bytes", "--max-abs-observation"),
        *("--max-abs-reward", "--max-abs-action", "--max-actors", "--max-pending-queries"),
        *("--inbox-queue-batches", "--max-spilled-batches", "--channel-bytes", "--wal-fsync"),
        *("--no-resume", "--keep-running", "--drain-timeout-s", "--exploration", "-e"),
        *("--exploration-param", "--final-eval-timeout-s", "--spaces", "--observation-slack"),
        *("--reward-scale-factor", "--demos", *ZENOH),
    },
    "actor": {
        *("-h", "--help", "--run-id", "--actor-id", "--env", "--env-kwargs", "--wrapper", "--env-import"),
        *("--seed", "--noise-seed", "--role", "--exploration", "--batch-size", "--flush-interval-s"),
        *("--queue-capacity", "--spool-max-mb", "--spool-dir", "--spool-fsync", "--ack-timeout-s"),
        *("--swap-at", "--sde-sample-freq", "--max-steps", "--max-episodes", "--eval-episodes"),
        *("--eval-every-steps", "--eval-between-episodes", "--hello-timeout-s", "--rt-priority", "--cpu"),
        *("--summary-file", "--api-url", "--token", "--token-file", "--allow-env", "--allow-import"),
        *("--allow-wrapper", "--allow-file", "--api-ca", "--intervene", "--record", "--video-dir", *ZENOH),
    },
    "launcher": {
        *("-h", "--help", "--env", "--run-id", "--runs-dir", "--hyperparams", "--hyperparams-entry"),
        *("-p", "--param", "--exploration", "-e", "--exploration-param", "--wrapper", "--port"),
        *("--torch-threads", "--no-spool", "--quiet", "--api", "--api-port", "--keep-api", "--intervene"),
        *("--demos", "--record", "--eval-videos"),
    },
    "cli": {
        *("-h", "--help", "--api-url", "--token", "--timeout", "--json", "--name", "--env", "-p"),
        *("--param", "--env-kwarg", "--exploration", "--exploration-param", "--start"),
    },
}
"""Each entry point's own flags: not options of the run."""
API_OWN = {
    "name",
    "run_id",
    "env",
    "env_kwargs",
    "env_imports",
    "wrappers",
    "spaces",
    "demos",
    "hyperparams",
    "exploration",
}
"""RunSpec fields that are not run options here (each has a declaration of its own, or is the api's)."""


def cli_create_parser() -> argparse.ArgumentParser:
    def sub(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
        (commands,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        found: argparse.ArgumentParser = commands.choices[name]
        return found

    return sub(sub(cli_parser(), "runs"), "create")


PARSERS = {
    "learner": learner_parser,
    "actor": actor_parser,
    "launcher": launcher_parser,
    "cli": cli_create_parser,
}
REQUIRED = {"learner": ["--run-id", "r"], "actor": ["--run-id", "r", "--actor-id", "a", "--env", "E"]}


def flags_of(parser: argparse.ArgumentParser) -> set[str]:
    return {flag for action in parser._actions for flag in action.option_strings}


@pytest.mark.parametrize("role", sorted(PARSERS))
def test_each_command_line_takes_exactly_its_declared_options(role: Role) -> None:
    parser = PARSERS[role]()
    declared = {o.flag(role) for o in options_for(role)}
    assert not declared & OWN[role], "a run option listed as the entry point's own"
    assert flags_of(parser) - OWN[role] == declared, "a flag neither declared nor the entry point's own"
    (group,) = [g for g in parser._action_groups if g.title == GROUP]
    in_group = {flag for action in group._group_actions for flag in action.option_strings}
    assert in_group == declared  # each added by add_run_arguments, none by hand under the same name


@pytest.mark.parametrize("role", sorted(PARSERS))
def test_each_flag_has_the_declared_type_choices_and_default(role: Role) -> None:
    parser = PARSERS[role]()
    by_flag = {flag: action for action in parser._actions for flag in action.option_strings}
    defaults = vars(parser.parse_args(REQUIRED.get(role, [])))
    for declared in options_for(role):
        action = by_flag[declared.flag(role)]
        assert defaults[action.dest] == declared.flag_default(role), declared.name
        if declared.kind is bool:
            assert isinstance(action, argparse._StoreTrueAction), declared.name
        else:
            assert (action.type, action.choices) == (declared.kind, declared.choices), declared.name


def _annotation(declared: RunOption) -> Any:
    """The RunSpec annotation an option implies (algorithm is a str: its validator names the choices)."""
    kind: Any = (
        Literal[declared.choices] if declared.choices and declared.name != "algorithm" else declared.kind
    )
    return kind | None if declared.api_optional else kind


def _same_type(annotation: Any, expected: Any) -> bool:
    if get_origin(annotation) in (Union, types.UnionType):
        return (
            get_origin(expected) in (Union, types.UnionType)
            and len(get_args(annotation)) == len(get_args(expected))
            and all(_same_type(a, e) for a, e in zip(get_args(annotation), get_args(expected), strict=True))
        )
    if get_origin(annotation) is Literal:
        return get_origin(expected) is Literal and get_args(annotation) == get_args(expected)
    return bool(annotation is expected)


def test_the_run_spec_has_exactly_the_declared_fields() -> None:
    top = {str(o.api) for o in options_for("api") if "." not in str(o.api)}
    assert set(RunSpec.model_fields) - API_OWN == top | {"eval"}
    nested = {str(o.api).removeprefix("eval.") for o in options_for("api") if "." in str(o.api)}
    assert set(EvalSpec.model_fields) == nested
    for declared in options_for("api"):
        model, name = (
            (EvalSpec, declared.api[5:]) if str(declared.api).startswith("eval.") else (RunSpec, declared.api)
        )
        field = model.model_fields[str(name)]
        assert field.default == (None if declared.api_optional else declared.default), declared.name
        assert field.description == declared.description(), declared.name
        low = [item.ge for item in field.metadata if isinstance(item, annotated_types.Ge)]
        high = [item.le for item in field.metadata if isinstance(item, annotated_types.Le)]
        assert (low or [None], high or [None]) == ([declared.low], [declared.high]), declared.name
        assert _same_type(field.annotation, _annotation(declared)), (declared.name, field.annotation)


def test_the_processes_own_defaults_are_the_declared_ones() -> None:
    """A LearnerSettings or LoopSettings built in code (tests, embedding) defaults as the flags do."""
    learner = LearnerSettings.__dataclass_fields__
    for declared in options_for("learner"):
        assert learner[declared.name].default == declared.default, declared.name
    loop = LoopSettings.__dataclass_fields__
    for declared in options_for("actor"):
        assert loop[declared.name].default == declared.default, declared.name


# -- what the entry points write for each other ----------------------------------------------------
CHANGED = {
    "algorithm": "ppo",
    "train_mode": "episodic",
    "workers": 3,
    "shared_noise": True,
    "seed": 7,
    "total_timesteps": 4096,
    "control_hz": 25.0,
    "sync_at_reset": True,
    "max_lead_steps": 64,
    "demo_ratio": 0.5,
    "sync_timeout_s": 12.5,
    "rollout_timeout_s": 2.5,
    "min_workers": 2,
    "barrier": "discard",
    "eval_every_steps": 512,
    "eval_episodes": 3,
    "final_eval_episodes": 4,
    "eval_every_episodes": 4,
    "checkpoint_every_steps": 999,
}
"""A value other than the default for every option."""


def test_every_option_has_a_changed_value_to_test_with() -> None:
    assert set(CHANGED) == {o.name for o in RUN_OPTIONS}
    assert all(CHANGED[o.name] != o.default for o in RUN_OPTIONS)


def at(body: dict[str, Any], path: str) -> Any:
    """The value at a RunSpec field path (``eval.every_steps``) of a spec body."""
    for part in path.split("."):
        body = body[part]
    return body


def spec_with(**values: Any) -> RunSpec:
    body: dict[str, Any] = {"name": "x", "env": "Pendulum-v1"}
    for name, value in values.items():
        *parents, key = str(option(name).api).split(".")
        place = body
        for parent in parents:
            place = place.setdefault(parent, {})
        place[key] = value
    return RunSpec.model_validate(body)


def learner_values(argv: list[str]) -> dict[str, Any]:
    """The learner's settings of its run options (named as the options) from its command line."""
    settings = settings_from_args(learner_parser().parse_args(argv))
    return {o.name: getattr(settings, o.name) for o in options_for("learner")}


@pytest.mark.parametrize("algorithm", ["sac", "ppo"])
def test_the_learner_command_line_of_a_run_spec_carries_every_learner_option(
    algorithm: str, tmp_path: Path
) -> None:
    on_policy = ("rollout_timeout_s", "min_workers")
    names = [o.name for o in options_for("learner") if (algorithm == "ppo") or o.name not in on_policy]
    values = {n: CHANGED[n] for n in names if not (algorithm == "ppo" and n == "train_mode")}
    values["algorithm"] = algorithm
    spec = spec_with(**values, **({"workers": 3} if algorithm == "ppo" else {}))
    argv = learner_argv("r", spec, tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
    got = learner_values(argv)
    for name, value in values.items():
        assert got[name] == value, name
    # left out, each is the learner's default (the declared one)
    default = learner_values(
        learner_argv("r", spec_with(), tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
    )
    assert default == {o.name: o.default for o in options_for("learner")}


def test_steady_local_passes_every_shared_option_to_its_children_and_the_api() -> None:
    argv: list[str] = []
    for declared in options_for("launcher"):
        value = CHANGED[declared.name]
        argv += (
            [declared.flag("launcher")] if declared.kind is bool else [declared.flag("launcher"), str(value)]
        )
    args = launcher_parser().parse_args(argv)
    assert run_values(args, "launcher") == {o.name: CHANGED[o.name] for o in options_for("launcher")}
    learner = learner_values(learner_command(args, "r", Path("runs/r"), "tcp/127.0.0.1:7447"))
    shared = [o for o in options_for("launcher") if "learner" in o.roles()]
    assert shared and all(learner[o.name] == CHANGED[o.name] for o in shared)
    actor = actor_parser().parse_args(actor_command(args, "r", Path("runs/r"), "tcp/127.0.0.1:7447", 0))
    shared = [o for o in options_for("launcher") if "actor" in o.roles()]
    assert shared and all(getattr(actor, o.dest("actor")) == CHANGED[o.name] for o in shared)
    evaluator = actor_parser().parse_args(
        actor_command(args, "r", Path("runs/r"), "tcp/127.0.0.1:7447", 0, "eval")
    )
    assert evaluator.sync_at_reset is False  # an evaluation actor never waits at reset
    spec = run_spec(args, "r")
    assert spec["workers"] == 3 and spec["total_timesteps"] == 4096
    shared = [o for o in options_for("launcher") if o.api is not None]
    assert shared and all(at(spec, str(o.api)) == CHANGED[o.name] for o in shared)


def test_the_cli_sends_every_option_it_is_given() -> None:
    argv = ["runs", "create", "--name", "x", "--env", "Pendulum-v1"]
    for declared in options_for("cli"):
        value = CHANGED[declared.name]
        argv += [declared.flag("cli")] if declared.kind is bool else [declared.flag("cli"), str(value)]
    body = create_spec(cli_parser().parse_args(argv))
    for declared in options_for("cli"):
        assert at(body, str(declared.api)) == CHANGED[declared.name], declared.name
    unset = cli_parser().parse_args(["runs", "create"])
    assert all(value is None for value in run_values(unset, "cli").values())  # a spec file's value stands
    assert create_spec(unset) == {}
