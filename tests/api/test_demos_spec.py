"""A run spec's demos: a dataset in the api's demos folder, passed to the learner as its path; a name
that climbs out, names nothing, or asks an on-policy run is refused at create by name."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from pydantic import ValidationError
from steady_actor.recorder import EpisodeRecorder
from steady_api.admission import refusals
from steady_api.executor import learner_argv
from steady_api.settings import ApiSettings
from steady_api.spec import RunSpec
from steady_learner.main import with_demo_spaces
from steady_learner.settings import build_parser, settings_from_args


def recorded(folder: Path) -> None:
    env = gym.make("Pendulum-v1")
    recorder = EpisodeRecorder(folder, env, "teleop")
    obs, _ = env.reset(seed=0)
    recorder.begin(obs, deterministic=False)
    for _ in range(3):
        action = np.zeros(1, np.float32)
        obs, reward, *_ = env.step(action)
        recorder.step(action, float(reward), obs, False, False)
    recorder.end(cut=True)
    recorder.close()


def test_a_named_dataset_reaches_the_learner_as_its_path(tmp_path: Path) -> None:
    settings = ApiSettings(demos_dir=tmp_path / "demos")
    recorded(tmp_path / "demos" / "arm" / "teleop-v0")
    spec = RunSpec(name="r", env="Pendulum-v1", demos="arm/teleop-v0", demo_ratio=0.5)
    assert refusals(spec, settings) == []
    argv = learner_argv("run-1", spec, tmp_path / "run", "tcp/127.0.0.1:7000", [], settings)
    learner = with_demo_spaces(settings_from_args(build_parser().parse_args(argv)))
    assert learner.demos == str((tmp_path / "demos" / "arm" / "teleop-v0").resolve())
    assert learner.demo_ratio == 0.5
    assert learner.spaces is not None and learner.spaces.observation.shape == (3,)  # the dataset's


@pytest.mark.parametrize(
    ("demos", "algorithm", "needle"),
    [
        ("nothing", "sac", "no Minari dataset 'nothing' in the api's demos folder"),
        ("arm", "sac", "no Minari dataset 'arm'"),  # a folder, but not a dataset
        ("arm/teleop-v0", "ppo", "ppo learns on-policy"),
    ],
)
def test_what_a_learner_could_not_use_is_refused_at_create(
    tmp_path: Path, demos: str, algorithm: str, needle: str
) -> None:
    settings = ApiSettings(demos_dir=tmp_path / "demos")
    recorded(tmp_path / "demos" / "arm" / "teleop-v0")
    spec = RunSpec(name="r", env="Pendulum-v1", demos=demos, algorithm=algorithm)
    [entry] = refusals(spec, settings)
    assert entry["loc"] == ("body", "demos") and needle in entry["msg"]


@pytest.mark.parametrize("demos", ["../runs", "a/../../etc", ".", "/etc/passwd", "a//b", "x" * 201])
def test_a_name_that_could_leave_the_demos_folder_is_invalid(demos: str) -> None:
    with pytest.raises(ValidationError, match="demos"):
        RunSpec(name="r", env="Pendulum-v1", demos=demos)
