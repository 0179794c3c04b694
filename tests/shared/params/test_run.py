"""The run options' declaration (steady_shared.params.run): consistent in itself, the one source of the
algorithm names, and the flags `add_run_arguments` derives from it. That every entry point takes
exactly these options is tests/test_run_options.py."""

from __future__ import annotations

import argparse

import pytest
from steady_shared.params import by_algorithm
from steady_shared.params.run import (
    ALGORITHMS,
    ON_POLICY,
    ROLES,
    RUN_OPTIONS,
    RunOption,
    add_run_arguments,
    option,
    options_for,
    run_values,
)
from steady_shared.protocol import messages


def test_names_are_unique_and_every_option_has_an_entry_point() -> None:
    names = [o.name for o in RUN_OPTIONS]
    assert len(names) == len(set(names))
    assert all(o.roles() for o in RUN_OPTIONS)
    for role in ROLES:
        if role != "api":
            flags = [o.flag(role) for o in options_for(role)]
            assert len(flags) == len(set(flags)), role
    apis = [o.api for o in RUN_OPTIONS if o.api]
    assert len(apis) == len(set(apis))


@pytest.mark.parametrize("declared", RUN_OPTIONS, ids=lambda o: o.name)
def test_each_default_is_one_the_option_accepts(declared: RunOption) -> None:
    assert isinstance(declared.default, declared.kind)
    if declared.choices:
        assert declared.default in declared.choices
    if declared.low is not None:
        assert declared.default >= declared.low
    if declared.high is not None:
        assert declared.default <= declared.high
    assert declared.meaning.endswith(".") and declared.form()
    assert declared.api_optional <= (declared.api is not None)


def test_the_algorithms_are_named_once() -> None:
    assert tuple(by_algorithm._CLASSES) == ALGORITHMS == option("algorithm").choices
    assert by_algorithm.ALGORITHMS is ALGORITHMS
    assert set(ON_POLICY) < set(ALGORITHMS)
    assert frozenset(ALGORITHMS) == messages.ALGORITHMS
    assert frozenset(ON_POLICY) == messages.ON_POLICY_ALGORITHMS


def test_descriptions_give_the_default_and_an_optional_fields_owner() -> None:
    assert option("seed").description().endswith("Default: 0.")
    assert option("total_timesteps").form() == "int 1..1e10"
    assert option("rollout_timeout_s").description().endswith("Default (null): the learner's, 30.0.")
    assert option("barrier").description().endswith("Default (null): the actor's, hold.")
    assert option("barrier").form() == "hold | discard"


@pytest.mark.parametrize("role", ["learner", "actor", "launcher", "cli"])
def test_add_run_arguments_adds_the_roles_options(role: str) -> None:
    parser = argparse.ArgumentParser()
    add_run_arguments(parser, role)  # type: ignore[arg-type]
    args = parser.parse_args([])
    expected = {o.name: o.flag_default(role) for o in options_for(role)}  # type: ignore[arg-type]
    assert run_values(args, role) == expected  # type: ignore[arg-type]
    if role == "cli":
        assert set(expected.values()) == {None}  # unset: the spec file's value, else the api's default


def test_a_flag_is_parsed_with_the_options_type_and_choices(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    add_run_arguments(parser, "learner")
    args = parser.parse_args(["--algo", "ppo", "--rollout-timeout-s", "2.5", "--min-workers", "3"])
    assert (args.algo, args.rollout_timeout_s, args.min_workers) == ("ppo", 2.5, 3)
    with pytest.raises(SystemExit):
        parser.parse_args(["--train-mode", "lazy"])
    assert "invalid choice: 'lazy'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parser.parse_args(["--seed", "1.5"])
    assert "--seed: invalid int value: '1.5'" in capsys.readouterr().err
    switch = argparse.ArgumentParser()
    add_run_arguments(switch, "cli")
    assert switch.parse_args(["--shared-noise"]).shared_noise is True


def test_bad_names_and_roles_are_refused_by_name() -> None:
    with pytest.raises(KeyError, match="no run option 'speed' \\(known: algorithm, train_mode"):
        option("speed")
    with pytest.raises(
        ValueError, match="role must be one of learner, actor, launcher, api, cli, got 'robot'"
    ):
        options_for("robot")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="RunSpec fields, not flags"):
        add_run_arguments(argparse.ArgumentParser(), "api")
    with pytest.raises(KeyError, match="learner takes no barrier"):
        option("barrier").flag("learner")
