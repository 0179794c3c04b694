"""The api's run spec against the learner it drives: the same hyperparameter names and rules, and
command lines that steady-learner and steady-actor parse back to the spec's values."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from pydantic import ValidationError
from steady_api import spec as api_spec
from steady_api.executor import learner_argv, yaml_value
from steady_api.settings import ApiSettings
from steady_api.spec import RunSpec
from steady_learner.common.params import ParamsError, load_given
from steady_learner.main import run_exploration
from steady_learner.settings import build_parser, settings_from_args
from steady_shared.params import sac as hyperparams
from steady_shared.params.sac import SACParams


def test_the_api_documents_every_shared_hyperparameter() -> None:
    fields = api_spec.SACHyperparams.model_fields
    assert set(fields) == set(hyperparams.known_keys()) | set(hyperparams.NOT_APPLICABLE)
    for key, about in hyperparams.describe().items():
        assert about["meaning"] in (fields[key].description or "") or key in api_spec.API_REFUSED


VALID: list[dict[str, Any]] = [
    {},
    {"learning_rate": 1e-5, "buffer_size": 5000, "batch_size": 32, "learning_starts": 0},
    {"learning_rate": "lin_7.3e-4", "train_freq": [1, "episode"], "gradient_steps": -1},
    {"ent_coef": "auto_0.1", "target_entropy": -2.0, "tau": 0.02, "gamma": 0.98},
    {"ent_coef": 0.2, "use_sde_at_warmup": True, "sde_sample_freq": 8, "train_freq": 4},
    {
        "policy_kwargs": {
            "net_arch": [64, 64],
            "log_std_init": -3,
            "use_expln": True,
            "activation_fn": "nn.Tanh",
        }
    },
    {"policy_kwargs": "dict(log_std_init=-3, net_arch=[400, 300])", "policy": "MlpPolicy"},
    {"policy_kwargs": {"net_arch": {"pi": [32], "qf": [64, 64]}, "n_critics": 3, "clip_mean": 2.0}},
    {"buffer_size": 1e5, "batch_size": 64.0, "learning_starts": 1e3},
    {"use_sde": False},
]
INVALID: list[dict[str, Any]] = [
    {"learning_rate": -1.0},
    {"learning_rate": "quick"},
    {"gradient_steps": 0},
    {"train_freq": [1, "hour"]},
    {"ent_coef": "manual"},
    {"sde_sample_freq": 0},
    {"policy_kwargs": {"net_arch": [-1]}},
    {"policy_kwargs": {"activation_fn": "nn.Sigmoid"}},
    {"policy_kwargs": {"full_std": True}},
    {"policy": "CnnPolicy"},
    {"frame_stack": 4},
    {"lr": 0.1},
    {"batch_size": 64.5},
    {"batch_size": "64"},
    {"replay_buffer_class": "HerReplayBuffer"},
]


@pytest.mark.parametrize("hyper", VALID)
def test_what_the_api_accepts_the_learner_accepts(hyper: dict[str, Any]) -> None:
    exploration = {"name": "gaussian"} if hyper.get("use_sde") is False else {"name": "gsde"}
    spec = RunSpec.model_validate(
        {"name": "x", "env": "Pendulum-v1", "hyperparams": hyper, "exploration": exploration}
    )
    given = spec.hyperparams.given()
    assert given == hyperparams.parse_hyperparams(hyper)  # stored typed: 1e5 is the int 100000
    SACParams.from_zoo({**given, "n_timesteps": spec.total_timesteps})


@pytest.mark.parametrize(
    "algorithm, hyper, strategy",
    [
        ("sac", {}, "gaussian"),  # a Zoo entry without use_sde explores as in the Zoo (issue 14)
        ("sac", {"use_sde": False}, "gaussian"),
        ("sac", {"use_sde": True}, "gsde"),
        ("ppo", {}, "gaussian"),
        ("ppo", {"use_sde": True}, "gsde"),
    ],
)
def test_without_a_strategy_the_hyperparameters_use_sde_decides(
    algorithm: str, hyper: dict[str, Any], strategy: str
) -> None:
    spec = RunSpec.model_validate(
        {"name": "x", "env": "Pendulum-v1", "algorithm": algorithm, "hyperparams": hyper}
    )
    assert spec.exploration_name == strategy
    assert spec.stored()["exploration"]["name"] == strategy  # stored resolved: a later default cannot move it


def test_use_sde_that_disagrees_with_the_strategy_is_refused_naming_the_field() -> None:
    with pytest.raises(ValidationError, match=r"hyperparams\.use_sde: false disagrees .*'gsde'"):
        RunSpec.model_validate(
            {
                "name": "x",
                "env": "Pendulum-v1",
                "hyperparams": {"use_sde": False},
                "exploration": {"name": "gsde"},
            }
        )


def test_a_stored_spec_that_no_longer_validates_is_read_with_its_reason() -> None:
    stored = {
        "name": "x",
        "env": "Pendulum-v1",
        "hyperparams": {"use_sde": False},
        "exploration": {"name": "gsde"},
        "odd": object(),
    }
    spec, error = RunSpec.read_stored(stored, "run-1")
    assert spec == {
        "name": "x",
        "env": "Pendulum-v1",
        "hyperparams": {"use_sde": False},
        "exploration": {"name": "gsde"},
    }
    assert error is not None and "use_sde" in error
    assert RunSpec.read_stored(["not", "a", "mapping"], "run-2")[1] is not None
    with pytest.raises(api_spec.StoredSpecError, match="use_sde"):
        RunSpec.from_stored(stored)


@pytest.mark.parametrize("hyper", INVALID)
def test_what_the_learner_refuses_the_api_refuses(hyper: dict[str, Any]) -> None:
    with pytest.raises(ValidationError):
        RunSpec.model_validate({"name": "x", "env": "Pendulum-v1", "hyperparams": hyper})
    with pytest.raises((ParamsError, TypeError)):
        SACParams.from_zoo(hyper)


@pytest.mark.parametrize(
    "value", [1e-5, 3e-4, 0.5, 1e20, -2.5e-7, 7, True, "auto", "lin_7.3e-4", [1, "episode"], {"a": [1.5e-3]}]
)
def test_values_survive_the_learners_yaml_reading(value: Any) -> None:
    assert yaml.safe_load(yaml_value(value)) == value


EXPLORATIONS = [
    {"name": "gsde", "params": {"sample_freq": 8}},
    {"name": "gsde"},
    {"name": "sde_obs", "params": {"sample_freq": -1}},
    {"name": "gaussian"},
    {"name": "ou", "params": {"sigma": 0.3, "theta": 0.15, "dt": 0.02}},
    {"name": "param_noise", "params": {"sigma": 0.2, "desired_action_stddev": 0.1}},
    {"name": "none"},
    {"name": "lowpass", "params": {"cutoff_hz": 2.5, "order": 3}},
]


@pytest.mark.parametrize("exploration", EXPLORATIONS)
def test_learner_command_line_parses_back_to_the_spec(tmp_path: Path, exploration: dict[str, Any]) -> None:
    spec = RunSpec.model_validate(
        {
            "name": "argv",
            "env": "Pendulum-v1",
            "hyperparams": {
                "learning_rate": 1e-5,
                "policy_kwargs": {"net_arch": [16, 16]},
                "train_freq": [1, "episode"],
                "ent_coef": "auto_0.1",
            },
            "exploration": exploration,
            "train_mode": "episodic",
            "seed": 42,
            "total_timesteps": 777,
            "eval": {"every_steps": 300, "episodes": 2},
            "checkpoint_every_steps": 250,
        }
    )
    settings = ApiSettings(learner_extra_args=["--publish-every-s", "1.5"])
    argv = learner_argv("run-1", spec, tmp_path, "tcp/127.0.0.1:7000", ["tcp/127.0.0.1:7450"], settings)
    args = build_parser().parse_args(argv)
    learner = settings_from_args(args)
    given = load_given(args.hyperparams, args.param, env_id=args.env_id)
    params = SACParams.from_zoo(given)
    assert given == {**spec.hyperparams.given(), "n_timesteps": 777}
    assert (learner.run_id, learner.run_dir, learner.train_mode, learner.seed) == (
        "run-1",
        tmp_path,
        "episodic",
        42,
    )
    assert learner.zenoh.listen == ("tcp/127.0.0.1:7000",) and learner.zenoh.connect == (
        "tcp/127.0.0.1:7450",
    )
    assert (learner.eval_every_steps, learner.eval_episodes, learner.checkpoint_every_steps) == (300, 2, 250)
    assert learner.publish_every_s == 1.5
    assert params.learning_rate == 1e-5 and params.n_timesteps == 777 and params.ent_coef == "auto_0.1"
    assert params.policy_kwargs == {"net_arch": [16, 16]} and params.train_freq == [1, "episode"]
    strategy = run_exploration(learner, params, given)
    assert strategy == spec.exploration_strategy()


def test_declared_spaces_reach_the_learner(tmp_path: Path) -> None:
    """Issue 15: a run's spaces come from its spec, not from whoever says hello first. The stored
    spec holds the compact form; the learner's --spaces parses back to the same boxes."""
    from steady_shared.protocol.spaces import RunSpaces

    spaces = {
        "observation": {"low": [-1, -1, -8], "high": [1, 1, 8]},
        "action": {"low": -2, "high": 2, "shape": [1]},
    }
    spec = RunSpec.model_validate({"name": "spaces", "env": "Pendulum-v1", "spaces": spaces})
    assert spec.spaces == RunSpaces.parse(spaces).to_json()
    argv = learner_argv("run-1", spec, tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
    assert settings_from_args(build_parser().parse_args(argv)).spaces == RunSpaces.parse(spaces)
    plain = RunSpec.model_validate({"name": "no-spaces", "env": "Pendulum-v1"})
    assert "--spaces" not in learner_argv("run-2", plain, tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
    refused = [
        ({**spaces, "action": {"low": "-inf", "high": 2, "shape": [1]}}, "non-finite bound"),
        ({"observation": spaces["observation"]}, "exactly observation and action"),
        (
            {**spaces, "observation": {"low": [-i - 1.5 for i in range(20000)], "high": 1e9}},
            "more than the learner's command",
        ),
    ]
    for bad, match in refused:
        with pytest.raises(ValidationError, match=match) as error:
            RunSpec.model_validate({"name": "bad", "env": "Pendulum-v1", "spaces": bad})
        assert error.value.errors()[0]["loc"] == ("spaces",)
