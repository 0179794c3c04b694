"""state.json carries the run's algorithm and the algorithm's own state; checkpoints written before the
seam (SAC's keys at the top level) still load, and a checkpoint resumes only under its algorithm."""

import json
from pathlib import Path

import pytest
from steady_learner import checkpoint
from steady_learner.sac.algorithm import SACAlgorithm
from steady_learner.service import Learner
from steady_learner.settings import LearnerSettings
from steady_shared.exploration.strategies import Exploration
from steady_shared.params.sac import SACParams
from steady_shared.zenoh.session import ZenohSettings


def test_state_round_trips_the_algorithm_and_its_state(tmp_path: Path) -> None:
    state = checkpoint.LearnerState(num_timesteps=7, algorithm="ppo", algorithm_state={"round": 3})
    checkpoint.save_state(tmp_path, state)
    assert checkpoint.load_state(tmp_path) == state


def test_a_state_written_before_the_seam_loads_as_sac(tmp_path: Path) -> None:
    old = {"num_timesteps": 500, "weights_version": 4, "owed_updates": 2.5, "episode_steps": {"a0": [1, 7]}}
    (tmp_path / checkpoint.STATE).write_text(json.dumps(old))
    state = checkpoint.load_state(tmp_path)
    assert state.algorithm == "sac" and state.num_timesteps == 500
    assert state.algorithm_state == {"owed_updates": 2.5, "episode_steps": {"a0": [1, 7]}}


def test_a_checkpoint_of_another_algorithm_is_not_resumed(tmp_path: Path) -> None:
    settings = LearnerSettings(run_id="r", run_dir=tmp_path, zenoh=ZenohSettings())
    checkpoint.save_state(settings.checkpoint_dir, checkpoint.LearnerState(algorithm="ppo"))
    (settings.checkpoint_dir / checkpoint.MODEL).write_bytes(b"not read")
    exploration = Exploration.parse("gsde")
    learner = Learner(settings, SACAlgorithm(settings, SACParams.from_zoo({}), exploration), exploration)
    with pytest.raises(ValueError, match="is of a ppo run, not sac: resume it with the same --algo"):
        learner.run()


def test_settings_and_algorithm_must_agree(tmp_path: Path) -> None:
    sac = LearnerSettings(run_id="r", run_dir=tmp_path, zenoh=ZenohSettings())
    ppo = LearnerSettings(run_id="r", run_dir=tmp_path, zenoh=ZenohSettings(), algorithm="ppo")
    exploration = Exploration.parse("gsde")
    with pytest.raises(ValueError, match="settings ask for 'ppo' but the algorithm is 'sac'"):
        Learner(ppo, SACAlgorithm(sac, SACParams.from_zoo({}), exploration), exploration)


def test_the_published_version_is_read_back_after_every_write_and_over_an_older_file(tmp_path: Path) -> None:
    (tmp_path / checkpoint.PUBLISHED).write_text("1234567", encoding="utf-8")  # an older learner's file
    published = checkpoint.PublishedVersion(tmp_path)
    assert checkpoint.last_published(tmp_path) == 1234567
    for version in (0, 9, 10, 2**62):
        published.record(version)
        assert checkpoint.last_published(tmp_path) == version  # nothing of a longer value left behind
    published.close()
    assert checkpoint.last_published(tmp_path / "none") == -1
