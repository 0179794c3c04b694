"""A TD3 run through the api: the strategy its hyperparameters imply is stored, a strategy TD3 cannot
use is a 422 naming why, and the learner's command line builds the same TD3 and strategy."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from steady_api.executor import learner_argv
from steady_api.settings import ApiSettings
from steady_api.spec import RunSpec
from steady_learner.main import build_algorithm
from steady_learner.settings import build_parser, settings_from_args
from steady_learner.td3.algorithm import TD3Algorithm


def td3_spec(hyperparams: dict[str, Any], exploration: dict[str, Any] | None = None) -> RunSpec:
    body: dict[str, Any] = {
        "name": "td3",
        "env": "Pendulum-v1",
        "algorithm": "td3",
        "hyperparams": hyperparams,
    }
    if exploration is not None:
        body["exploration"] = exploration
    return RunSpec.model_validate(body)


@pytest.mark.parametrize(
    ("hyperparams", "name", "params"),
    [
        ({"use_sde": True, "train_freq": 64, "gradient_steps": 64}, "gsde", {"sample_freq": 64}),
        ({"noise_type": "normal", "noise_std": 0.2}, "normal", {"sigma": 0.2}),
        (
            {"noise_type": "ornstein-uhlenbeck", "noise_std": 0.3},
            "ou",
            {"sigma": 0.3, "theta": 0.15, "dt": 0.01},
        ),
        ({}, "none", {}),
    ],
)
def test_the_learner_builds_the_td3_and_strategy_the_spec_stores(
    tmp_path: Path, hyperparams: dict[str, Any], name: str, params: dict[str, Any]
) -> None:
    spec = td3_spec(hyperparams)
    assert spec.exploration_name == name
    argv = learner_argv("run-1", spec, tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
    args = build_parser().parse_args(argv)
    algorithm, exploration = build_algorithm(
        settings_from_args(args), args.hyperparams, args.param, args.env_id
    )
    assert isinstance(algorithm, TD3Algorithm) and algorithm.hello_fields()["algorithm"] == "td3"
    assert (exploration.name, exploration.params) == (name, params)
    assert algorithm.td3_params.use_sde is (name == "gsde")


@pytest.mark.parametrize(
    ("hyperparams", "exploration", "message"),
    [
        ({}, {"name": "gaussian"}, "NormalActionNoise is normal"),
        ({}, {"name": "lowpass"}, "deterministic"),
        ({"noise_type": "normal"}, {"name": "ou"}, "disagrees"),
        ({"use_sde": False}, {"name": "gsde"}, "use_sde"),
        ({"ent_coef": "auto"}, None, "unknown TD3 hyperparameter"),
        ({"noise_std": 3e38}, None, "noise_std"),
    ],
)
def test_a_td3_spec_that_cannot_run_is_refused_with_the_reason(
    hyperparams: dict[str, Any], exploration: dict[str, Any] | None, message: str
) -> None:
    with pytest.raises(ValidationError, match=message):
        td3_spec(hyperparams, exploration)
