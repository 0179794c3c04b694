"""steady-actor --teleop: a person (here the scripted swing-up expert) records demonstrations with no
learner and no policy; the robot holds its safe action when the source commands nothing. A real
process, numpy only."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import minari
import numpy as np
import pytest

pytestmark = pytest.mark.process  # each test runs steady-actor in a process of its own


def teleop(tmp_path: Path, source: str, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "steady_actor.main",
            "--teleop",
            "--intervene",
            source,
            "--env",
            "Pendulum-v1",
            "--record",
            str(tmp_path / "demos"),
            "--summary-file",
            str(tmp_path / "summary.json"),
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_teleoperated_episodes_become_a_minari_dataset(tmp_path: Path) -> None:
    done = teleop(tmp_path, "steady_actor.intervention.experts:pendulum_swingup", "--max-episodes", "2")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["recorded_episodes"] == 2 and summary["intervened_steps"] == 400 == summary["steps"]
    assert summary["heavy_modules_loaded"] == []
    dataset = minari.MinariDataset(tmp_path / "demos" / "data")
    episodes = list(dataset.iterate_episodes())
    assert [len(e.rewards) for e in episodes] == [200, 200]
    assert all(e.infos["intervened"][1:].all() and not e.infos["intervened"][0] for e in episodes)
    assert np.mean([e.rewards.sum() for e in episodes]) > -400  # the expert swings it up


def test_steps_the_source_leaves_hold_the_safe_action(tmp_path: Path) -> None:
    done = teleop(tmp_path, "steady_actor.intervention.experts:pendulum_catch", "--max-steps", "50")
    assert done.returncode == 0, done.stderr
    episode = next(minari.MinariDataset(tmp_path / "demos" / "data").iterate_episodes())
    held = ~episode.infos["intervened"][1:]
    assert held.any() and (episode.actions[held] == 0.0).all()  # Pendulum's safe action: zero torque
    assert episode.truncations[-1]  # stopped at --max-steps: kept, truncated


def test_teleop_needs_a_source_and_no_policy(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "steady_actor.main", "--teleop", "--env", "Pendulum-v1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "--teleop takes an --intervene source" in done.stderr
