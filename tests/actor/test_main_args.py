"""steady-actor's command line: a delivery or handshake flag out of range is a usage error naming it."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest
from steady_actor.main import main
from steady_actor.recorder import EpisodeRecorder


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--ack-timeout-s", "-1"),
        ("--ack-timeout-s", "nan"),
        ("--spool-max-mb", "0"),
        ("--queue-capacity", "0"),
        ("--hello-timeout-s", "inf"),
    ],
)
def test_an_out_of_range_flag_is_a_usage_error(
    flag: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--run-id", "r", "--actor-id", "a", "--env", "Pendulum-v1", flag, value])
    assert info.value.code == 2
    assert f"{flag} must be a finite number > 0" in capsys.readouterr().err


def test_barrier_takes_hold_or_discard(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--run-id", "r", "--actor-id", "a", "--env", "Pendulum-v1", "--barrier", "spin"])
    assert info.value.code == 2
    assert "--barrier: invalid choice: 'spin'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "needle"),
    [
        (["--intervene", "joystick"], "--intervene: unknown source 'joystick'"),
        (["--intervene", "no_such_module_q:f"], "cannot import no_such_module_q"),
    ],
)
def test_an_intervention_source_it_cannot_make_is_a_usage_error(
    flags: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--run-id", "r", "--actor-id", "a", "--env", "Pendulum-v1", *flags])
    assert info.value.code == 2
    assert needle in capsys.readouterr().err


def test_a_recording_of_another_robot_is_not_appended_to(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    car = gym.make("MountainCarContinuous-v0")
    EpisodeRecorder(tmp_path / "d", car, "car").close()
    with pytest.raises(SystemExit) as info:
        main(["--run-id", "r", "--actor-id", "a", "--env", "Pendulum-v1", "--record", str(tmp_path / "d")])
    assert info.value.code == 2
    assert "that dataset's observation space is" in capsys.readouterr().err
