"""Demonstrations end to end with real processes: a robot records a teleoperated run with
steady-actor --record (a scripted person commanding every step), Minari reads what it wrote, and a
new SAC run learns from it with --demos; a dataset made with Minari's own API loads by its id; a
dataset that does not fit the run is refused at start by name."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest
from minari.data_collector.episode_buffer import EpisodeBuffer

from .conftest import Processes, read_json, wait_exit

SWINGUP = "steady_actor.intervention.experts:pendulum_swingup"


def test_a_recorded_teleoperation_is_a_minari_dataset_a_new_run_learns_from(
    processes: Processes, tmp_path: Path
) -> None:
    demos = tmp_path / "teleop"
    first = processes.learner(tmp_path / "first", "-p", "n_timesteps=400")
    person = processes.actor("a0", "--max-steps", "400", "--intervene", SWINGUP, "--record", str(demos))
    assert wait_exit(first, 120) == 0 and wait_exit(person, 30) == 0
    recorded = read_json(tmp_path / "a0.json")
    assert recorded["recorded_episodes"] >= 2 and recorded["record_errors"] == 0

    dataset = minari.MinariDataset(demos / "data")  # Minari's own reader
    episodes = list(dataset.iterate_episodes())
    assert len(episodes) == recorded["recorded_episodes"]
    training = [e for e in episodes if len(e.rewards) and e.infos["intervened"][1:].all()]
    assert sum(len(e.rewards) for e in training) == 400  # every training step, commanded by the person
    assert all(e.observations.shape == (len(e.rewards) + 1, 3) for e in episodes)
    assert float(np.mean([e.rewards.sum() for e in training if len(e.rewards) == 200])) > -400

    run_dir = tmp_path / "second"
    learner = processes.learner(
        run_dir, "-p", "n_timesteps=300", "--demos", str(demos), "--demo-ratio", "0.5", name="learner-2"
    )
    robot = processes.actor("a1", "--seed", "4", "--max-steps", "300")
    assert wait_exit(learner, 120) == 0 and wait_exit(robot, 30) == 0
    summary = read_json(run_dir / "summary.json")
    total = sum(len(e.rewards) for e in episodes)
    assert summary["counters"]["demos/transitions"] == total
    assert summary["num_timesteps"] == 300  # the demonstrations are not the run's own steps
    with (run_dir / "checkpoint" / "replay_buffer.pkl").open("rb") as handle:
        buffer = pickle.load(handle)
    assert buffer.size() == total + 300 and buffer.demos.size() == total and buffer.demo_ratio == 0.5
    stored = buffer.demos.observations[:total, 0]
    np.testing.assert_array_equal(stored[:3], episodes[0].observations[:3])


def make_minari_dataset(root: Path, dataset_id: str, env_id: str) -> None:
    """Two 20-step episodes of random actions, written with Minari's own public API."""
    env = gym.make(env_id)
    env.action_space.seed(0)
    buffers = []
    for seed in range(2):
        obs, actions, rewards = [env.reset(seed=seed)[0]], [], []
        for _ in range(20):
            action = env.action_space.sample()
            next_obs, r, *_ = env.step(action)
            obs.append(next_obs)
            actions.append(np.asarray(action, np.float32))
            rewards.append(float(r))
        buffers.append(
            EpisodeBuffer(
                observations=np.array(obs),
                actions=np.array(actions),
                rewards=rewards,
                terminations=[False] * 20,
                truncations=[False] * 19 + [True],
            )
        )
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            env=env,
            eval_env=env_id,
            algorithm_name="random",
            author="Steady tests",
            author_email="tests@localhost",
            code_permalink="tests/integration/test_demos.py",
            description="uniform random actions",
            ref_min_score=0.0,
            ref_max_score=1.0,
        )
    finally:
        del os.environ["MINARI_DATASETS_PATH"]


def test_a_minari_dataset_loads_by_id_and_one_for_another_robot_is_refused(
    processes: Processes, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "minari"
    make_minari_dataset(root, "pendulum/random-v0", "Pendulum-v1")
    make_minari_dataset(root, "car/random-v0", "MountainCarContinuous-v0")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))  # the learners inherit it

    run_dir = tmp_path / "by-id"
    learner = processes.learner(run_dir, "-p", "n_timesteps=150", "--demos", "pendulum/random-v0")
    robot = processes.actor("a0", "--max-steps", "150")
    assert wait_exit(learner, 120) == 0 and wait_exit(robot, 30) == 0
    assert read_json(run_dir / "summary.json")["counters"]["demos/transitions"] == 40

    pendulum = (
        '{"observation": {"low": [-1, -1, -8], "high": [1, 1, 8]}, '
        '"action": {"low": -2, "high": 2, "shape": [1]}}'
    )
    refused = processes.learner(
        tmp_path / "car", "--demos", "car/random-v0", "--spaces", pendulum, name="learner-car"
    )
    assert wait_exit(refused, 60) == 2
    assert "its spaces are not the ones --spaces declares" in refused.log_path.read_text()
    missing = processes.learner(tmp_path / "none", "--demos", str(tmp_path / "nothing"), name="learner-none")
    assert wait_exit(missing, 60) == 2
    assert "no Minari dataset there" in missing.log_path.read_text()
    # without --spaces the dataset's spaces are the run's: a Pendulum robot is refused at its hello
    car = processes.learner(tmp_path / "car-run", "--demos", "car/random-v0", name="learner-car-run")
    robot = processes.actor("a1", "--hello-timeout-s", "20")
    assert wait_exit(robot, 60) == 2
    car.interrupt()
    assert wait_exit(car, 30) == 0
