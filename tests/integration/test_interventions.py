"""Interventions end to end with real processes: a scripted person catches the pendulum near the
top; every step it commanded reaches the learner flagged, is counted, lands in SAC's intervention
buffer (and its checkpoint) and stays out of PPO's losses."""

from __future__ import annotations

import csv
import pickle
from pathlib import Path

from .conftest import Processes, read_json, wait_exit
from .test_ppo import STEPS, ppo_learner

CATCH = "steady_actor.intervention.experts:pendulum_catch"
SWINGUP = "steady_actor.intervention.experts:pendulum_swingup"


def test_sac_stores_every_intervened_step_and_samples_its_buffer(
    processes: Processes, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(run_dir, "-p", "n_timesteps=800", "--demo-ratio", "0.5")
    actor = processes.actor("a0", "--seed", "3", "--max-steps", "800", "--intervene", CATCH)
    assert wait_exit(learner, 120) == 0
    assert wait_exit(actor, 30) == 0

    summary = read_json(run_dir / "summary.json")
    sent = read_json(tmp_path / "a0.json")
    assert sent["intervention"] == CATCH
    assert sent["intervened_steps"] > 0 and sent["takeovers"] > 0
    assert summary["num_timesteps"] == 800
    counters = summary["counters"]
    assert counters["transport/transitions"] == sent["sent_transitions"] == 800
    assert counters["interventions/steps"] == sent["intervened_steps"]
    with (run_dir / "episodes.csv").open(newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if r["deterministic"] == "0"]
    assert sum(int(r["intervened_steps"]) for r in rows) == sent["intervened_steps"]
    rate = summary["metrics"]["rollout/intervention_rate"]
    assert 0 < rate < 1
    with (run_dir / "checkpoint" / "replay_buffer.pkl").open("rb") as handle:
        buffer = pickle.load(handle)
    assert buffer.demo_ratio == 0.5
    assert buffer.demos.size() == sent["intervened_steps"]
    assert buffer.size() == 800


def test_ppo_rounds_train_on_the_policy_steps_only(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    learner = ppo_learner(processes, run_dir, "-p", f"n_timesteps={8 * 2 * STEPS}")
    person = processes.actor("a0", "--seed", "1", "--intervene", SWINGUP)  # commands every step
    robot = processes.actor("a1", "--seed", "2")
    assert wait_exit(learner, 120) == 0
    for actor in (person, robot):
        assert wait_exit(actor, 30) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 8 * 2 * STEPS
    assert summary["metrics"]["rollout/rounds"] == 8
    assert summary["counters"]["interventions/steps"] == 8 * STEPS  # a0's half of every round
    assert read_json(tmp_path / "a1.json")["intervened_steps"] == 0
    assert read_json(tmp_path / "a0.json")["intervened_steps"] >= 8 * STEPS
