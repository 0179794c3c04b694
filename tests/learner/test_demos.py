"""--demos refuses what does not fit the run, by name: other shapes, actions beyond the bounds,
non-finite values, an empty dataset, a path with no dataset, an on-policy run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from steady_actor.recorder import EpisodeRecorder
from steady_learner.demos import demo_spaces, load_demos
from steady_learner.settings import LearnerSettings
from steady_shared.protocol.messages import BoxSpace
from steady_shared.zenoh.session import ZenohSettings

OBS = BoxSpace.of([-1.0, -1.0, -8.0], [1.0, 1.0, 8.0])
ACT = BoxSpace.of([-2.0], [2.0])


def record(
    path: Path, env_id: str = "Pendulum-v1", *, action: Any = 0.5, reward: float | None = None, steps: int = 5
) -> Path:
    env = gym.make(env_id)
    recorder = EpisodeRecorder(path, env, "test")
    obs, _ = env.reset(seed=0)
    recorder.begin(obs, deterministic=False, seed=0)
    for t in range(steps):
        a = np.full(env.action_space.shape, action, np.float32)
        next_obs, r, *_ = env.step(np.clip(a, env.action_space.low, env.action_space.high))
        recorder.step(a, float(r) if reward is None else reward, next_obs, False, t == steps - 1)
    recorder.end(cut=False)
    recorder.close()
    assert recorder.episodes_written == (1 if steps else 0)
    return path


def test_a_recording_loads_as_transitions_with_its_spaces(tmp_path: Path) -> None:
    demos = load_demos(str(record(tmp_path / "d")), OBS, ACT)
    assert demos.size == 5 and demos.episodes == 1
    np.testing.assert_array_equal(demos.observations[1:], demos.next_observations[:-1])
    assert demos.truncated.tolist() == [False] * 4 + [True] and not demos.terminated.any()
    assert demo_spaces(str(tmp_path / "d")).action == ACT
    assert load_demos(str(tmp_path / "d" / "data"), OBS, ACT).size == 5  # the data folder itself


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"action": 2.5}, "5 action value(s) outside the run's action bounds"),
        ({"action": np.nan}, "are not all finite"),
        ({"reward": float("inf")}, "rewards are not all finite"),
        ({"steps": 0}, "holds no steps"),
    ],
)
def test_crafted_datasets_are_refused_by_name(tmp_path: Path, kwargs: dict[str, Any], needle: str) -> None:
    path = record(tmp_path / "d", **kwargs)
    with pytest.raises(ValueError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        load_demos(str(path), OBS, ACT)


def test_another_robots_dataset_and_no_dataset_are_refused(tmp_path: Path) -> None:
    car = record(tmp_path / "car", "MountainCarContinuous-v0")
    with pytest.raises(ValueError, match=r"observation space has shape \[2\], the run's \[3\]"):
        load_demos(str(car), OBS, ACT)
    with pytest.raises(ValueError, match="no Minari dataset there"):
        demo_spaces(str(tmp_path / "nothing"))
    (tmp_path / "junk" / "data").mkdir(parents=True)
    (tmp_path / "junk" / "data" / "metadata.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a readable Minari dataset"):
        demo_spaces(str(tmp_path / "junk"))


def test_an_on_policy_run_takes_no_demonstrations() -> None:
    with pytest.raises(ValueError, match="ppo learns on-policy"):
        LearnerSettings(
            run_id="r", run_dir=Path("r"), zenoh=ZenohSettings(), algorithm="ppo", demos="somewhere"
        )
