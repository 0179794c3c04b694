"""A run's declared spaces (`--spaces`, the api's `spaces`): the JSON form round-trips gymnasium's
own boxes exactly, and every malformed declaration is refused naming the field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from steady_shared.protocol.messages import BoxSpace
from steady_shared.protocol.spaces import MAX_SPACE_ELEMENTS, RunSpaces, SpacesError

PENDULUM = {
    "observation": {"low": [-1, -1, -8], "high": [1, 1, 8]},
    "action": {"low": -2, "high": 2, "shape": [1]},
}


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "MountainCarContinuous-v0"])
def test_gymnasiums_spaces_round_trip_exactly(env_id: str) -> None:
    env = gym.make(env_id)
    observation = BoxSpace.of(env.observation_space.low, env.observation_space.high)  # type: ignore[attr-defined]
    action = BoxSpace.of(env.action_space.low, env.action_space.high)  # type: ignore[attr-defined]
    spaces = RunSpaces(observation, action)
    again = RunSpaces.load(spaces.dumps())
    assert again.observation == observation and again.action == action
    assert again.differences(observation, action) == ""


def test_the_compact_form_and_unbounded_observations() -> None:
    spaces = RunSpaces.parse(
        {
            "observation": {"low": "-inf", "high": "inf", "shape": [17]},
            "action": {"low": -1, "high": 1, "shape": [6]},
        }
    )
    assert spaces.observation.shape == (17,) and np.isinf(spaces.observation.low).all()
    assert spaces.to_json()["observation"] == {"low": "-inf", "high": "inf", "shape": [17]}
    pendulum = RunSpaces.parse(PENDULUM)
    assert pendulum.to_json() == {
        "observation": {"low": [-1.0, -1.0, -8.0], "high": [1.0, 1.0, 8.0], "shape": [3]},
        "action": {"low": -2.0, "high": 2.0, "shape": [1]},
    }
    other = BoxSpace.of(-np.ones(3), np.ones(3))
    assert pendulum.differences(other, pendulum.action) == "observation [3] (declared [3], bounds differ)"
    assert "action [2] (declared [1])" in pendulum.differences(
        pendulum.observation, BoxSpace.of([-1, -1], [1, 1])
    )


def test_a_file_holds_the_same_json(tmp_path: Path) -> None:
    path = tmp_path / "spaces.json"
    path.write_text(json.dumps(PENDULUM))
    assert RunSpaces.load(str(path)) == RunSpaces.parse(PENDULUM)
    with pytest.raises(SpacesError, match="cannot read the spaces file"):
        RunSpaces.load(str(tmp_path / "missing.json"))
    with pytest.raises(SpacesError, match="not JSON"):
        RunSpaces.load("{nope")


@pytest.mark.parametrize(
    ("spaces", "match"),
    [
        ({"observation": PENDULUM["observation"]}, "exactly observation and action"),
        ({**PENDULUM, "reward": {}}, "exactly observation and action"),
        ([1, 2], "exactly observation and action"),
        ({**PENDULUM, "action": {"low": -2, "high": 2}}, "action: scalar bounds need a shape"),
        ({**PENDULUM, "action": {"low": [-2], "high": [2], "dtype": "f"}}, "action must be an object"),
        ({**PENDULUM, "action": {"low": [-2], "high": [2, 3]}}, "action.low has shape"),
        ({**PENDULUM, "action": {"low": [[-2], [1, 2]], "high": 2}}, "not a rectangular array"),
        ({**PENDULUM, "action": {"low": [float("nan")], "high": [2]}}, "NaN"),
        ({**PENDULUM, "action": {"low": [True], "high": [2]}}, "must be numbers"),
        ({**PENDULUM, "action": {"low": ["x"], "high": [2]}}, "must be numbers"),
        ({**PENDULUM, "action": {"low": [3], "high": [2]}}, "low > high"),
        ({**PENDULUM, "action": {"low": "-inf", "high": 1, "shape": [1]}}, "non-finite bound"),
        ({**PENDULUM, "action": {"low": 1, "high": 1, "shape": [1]}}, "empty range"),
        ({**PENDULUM, "action": {"low": 0, "high": 1, "shape": [2**63]}}, "shape must be a list of positive"),
        ({**PENDULUM, "action": {"low": 0, "high": 1, "shape": [0]}}, "shape must be a list of positive"),
        ({**PENDULUM, "action": {"low": 0, "high": 1, "shape": [MAX_SPACE_ELEMENTS, 2]}}, "more than"),
        ({**PENDULUM, "action": {"low": 0, "high": 3e38, "shape": [1]}}, ""),  # finite in float32: allowed
    ],
)
def test_malformed_declarations_are_refused_naming_the_field(spaces: Any, match: str) -> None:
    if not match:
        assert RunSpaces.parse(spaces).action.shape == (1,)
        return
    with pytest.raises(SpacesError, match=match):
        RunSpaces.parse(spaces)
