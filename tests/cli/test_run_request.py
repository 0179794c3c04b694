"""Run specs from files and flags: flags override, KEY=VALUE values are read as JSON when they parse."""

import json
from pathlib import Path

import pytest
from steady_cli.run_request import SpecError, build_spec, parse_assignment, parse_value

NO_FLAGS: dict = {
    "scalars": {},
    "hyperparams": [],
    "env_kwargs": [],
    "exploration": None,
    "exploration_params": [],
    "nested": {},
}


def test_values_are_json_when_they_parse() -> None:
    assert parse_value("3e-4") == pytest.approx(3e-4)
    assert parse_value("true") is True
    assert parse_value("[64, 64]") == [64, 64]
    assert parse_value("tanh") == "tanh"
    assert parse_value('"8"') == "8"
    assert parse_assignment("learning_rate = 0.001", "-p") == ("learning_rate", 0.001)
    with pytest.raises(SpecError, match="-p expects KEY=VALUE"):
        parse_assignment("learning_rate", "-p")


def test_yaml_file_merged_with_flags(tmp_path: Path) -> None:
    spec_file = tmp_path / "run.yaml"
    spec_file.write_text(
        "name: demo\nenv: Pendulum-v1\nworkers: 1\nhyperparams:\n  learning_rate: 0.001\n  gamma: 0.98\n"
        "exploration:\n  name: gsde\n  params:\n    sde_sample_freq: 8\n"
    )
    spec = build_spec(
        spec_file,
        scalars={"workers": 2, "seed": None, "name": "override"},
        hyperparams=["gamma=0.99", "batch_size=64"],
        env_kwargs=["g=9.81"],
        exploration=None,
        exploration_params=["log_std_init=-2"],
        nested={"eval.every_steps": 1000, "eval.episodes": None},
    )
    assert spec == {
        "name": "override",
        "env": "Pendulum-v1",
        "workers": 2,
        "hyperparams": {"learning_rate": 0.001, "gamma": 0.99, "batch_size": 64},
        "env_kwargs": {"g": 9.81},
        "exploration": {"name": "gsde", "params": {"sde_sample_freq": 8, "log_std_init": -2}},
        "eval": {"every_steps": 1000},
    }


def test_json_file_and_flags_only(tmp_path: Path) -> None:
    spec_file = tmp_path / "run.json"
    spec_file.write_text(json.dumps({"env": "Pendulum-v1", "eval": {"episodes": 3}}))
    spec = build_spec(spec_file, **{**NO_FLAGS, "nested": {"eval.every_steps": 500}, "exploration": "gsde"})
    assert spec == {
        "env": "Pendulum-v1",
        "eval": {"episodes": 3, "every_steps": 500},
        "exploration": {"name": "gsde", "params": {}},
    }
    assert build_spec(None, **{**NO_FLAGS, "scalars": {"env": "Pendulum-v1", "seed": 3}}) == {
        "env": "Pendulum-v1",
        "seed": 3,
    }


@pytest.mark.parametrize(
    ("text", "suffix", "message"),
    [
        ("{not json", ".json", "not valid JSON"),
        ("- a\n- b\n", ".yaml", "must be a mapping, got list"),
        ("a: [1, 2\n", ".yml", "not valid YAML"),
    ],
)
def test_bad_files_name_the_problem(tmp_path: Path, text: str, suffix: str, message: str) -> None:
    path = tmp_path / f"spec{suffix}"
    path.write_text(text)
    with pytest.raises(SpecError, match=message):
        build_spec(path, **NO_FLAGS)
    with pytest.raises(SpecError, match="cannot read spec file"):
        build_spec(tmp_path / "missing.yaml", **NO_FLAGS)


def test_hyperparameters_are_checked_and_typed_with_the_shared_rules(tmp_path: Path) -> None:
    spec_file = tmp_path / "run.yaml"
    spec_file.write_text(
        "name: z\nenv: Pendulum-v1\nhyperparams:\n  learning_rate: 1e-3\n  buffer_size: 1e5\n"
    )
    spec = build_spec(
        spec_file, **{**NO_FLAGS, "hyperparams": ['train_freq=[1, "episode"]', "batch_size=64.0"]}
    )
    assert spec["hyperparams"] == {
        "learning_rate": 1e-3,  # a number: YAML 1.2 floats, as the learner reads them
        "buffer_size": 100_000,
        "train_freq": [1, "episode"],
        "batch_size": 64,
    }
    assert type(spec["hyperparams"]["buffer_size"]) is int


@pytest.mark.parametrize(
    ("flag", "words"),
    [
        ("batch_size=64.5", "hyperparams.batch_size: expected an integer, got 64.5"),
        ("lr=0.1", "hyperparams.lr: unknown SAC hyperparameter (known: policy, learning_rate"),
        ("n_envs=4", "hyperparams.n_envs: cannot be set here"),
        (
            "n_timesteps=1000",
            "hyperparams.n_timesteps: cannot be set here: the budget is the run's total_timesteps",
        ),
        ("policy_kwargs=dict(net_arch=[0])", "hyperparams.policy_kwargs: net_arch"),
    ],
)
def test_a_bad_hyperparameter_is_named_before_anything_is_sent(flag: str, words: str) -> None:
    with pytest.raises(SpecError) as caught:
        build_spec(None, **{**NO_FLAGS, "hyperparams": [flag]})
    assert str(caught.value).startswith(words), caught.value
