"""The learner's training credit holds SAC's update-to-data ratio (issue 14): free-running actors wait
for the learner, as SB3's `learn()` alternates collecting and training; a real-time actor never waits
mid-episode; training returns are over complete episodes; every run ends with a final evaluation."""

from __future__ import annotations

import csv
import signal
import time
from pathlib import Path

import gymnasium as gym
import pytest
from stable_baselines3 import SAC

from tests.waiting import wait_until

from .conftest import Processes, read_json, wait_exit

BUDGET = 500  # not a multiple of 200: every actor ends in a cut episode
LEARNING_STARTS = 100  # conftest.TINY
LEAD = 128  # the default max_lead_steps


def sb3_updates(total_timesteps: int) -> int:
    """The gradient steps SB3's own SAC.learn() takes for this budget with the same schedule."""
    model = SAC(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        learning_starts=LEARNING_STARTS,
        batch_size=32,
        buffer_size=5000,
        policy_kwargs={"net_arch": [16, 16]},
        use_sde=True,
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps)
    return int(model._n_updates)


def episodes_rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "episodes.csv").open() as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("n_actors", [1, 3])
def test_free_running_actors_wait_so_the_run_keeps_sb3s_update_ratio(
    processes: Processes, tmp_path: Path, n_actors: int
) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(run_dir, "-p", f"n_timesteps={BUDGET}", "--final-eval-episodes", "2")
    actors = [processes.actor(f"a{i}", "--seed", str(i + 1)) for i in range(n_actors)]  # control_hz 0
    assert wait_exit(learner, 180) == 0
    for actor in actors:
        assert wait_exit(actor, 30) == 0

    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == BUDGET
    assert summary["n_updates"] == sb3_updates(BUDGET) == BUDGET - LEARNING_STARTS
    metrics = summary["metrics"]
    assert metrics["train/updates_per_step"] == pytest.approx(metrics["train/scheduled_updates_per_step"])
    assert metrics["lead/max_lead_steps"] == LEAD
    stats = [read_json(tmp_path / f"a{i}.json") for i in range(n_actors)]
    for stat in stats:
        assert stat["grants_credit"] and stat["max_lead_steps"] == LEAD
        assert stat["max_lead_seen"] <= LEAD  # never more than the bound ahead of training
        assert stat["lead_waits"] > 0 and stat["lead_wait_s"] > 0
    # without the credit a free-running Pendulum actor takes thousands of steps in this time
    assert sum(s["steps_total"] for s in stats) <= BUDGET + n_actors * LEAD
    assert metrics["lead/actor_wait_s"] > 0

    # the final evaluation: the final weights, deterministic, recorded in summary.json and evaluations.csv
    final = summary["final_evaluation"]
    assert final["complete"] and final["episodes"] == 2 and final["num_timesteps"] == BUDGET
    with (run_dir / "evaluations.csv").open() as handle:
        evaluations = list(csv.DictReader(handle))
    assert [int(row["num_timesteps"]) for row in evaluations] == [BUDGET]

    # training returns are over complete episodes only: the stop cuts the episode each actor was in
    rows = episodes_rows(run_dir)
    train = [r for r in rows if r["deterministic"] == "0"]
    cut = [r for r in train if r["cut"] == "1"]
    assert all(int(r["length"]) == 200 for r in train if r["cut"] == "0")  # Pendulum's full length
    assert len(cut) == metrics["rollout/cut_episodes"] >= 1
    assert summary["smoothness"]["train"]["episodes"] == len(train) - len(cut)


def test_a_real_time_actor_is_never_held_mid_episode(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    # 8 gradient steps per env step: the learner falls far behind a 100 Hz robot
    learner = processes.learner(
        run_dir,
        "-p",
        "n_timesteps=400",
        "--updates-per-step",
        "8",
        "--max-lead-steps",
        "16",
        "--final-eval-episodes",
        "0",
    )
    actor = processes.actor("robot", "--control-hz", "100")
    assert wait_exit(learner, 180) == 0
    assert wait_exit(actor, 30) == 0
    stat = read_json(tmp_path / "robot.json")
    assert stat["max_lead_seen"] > 16  # its lead went past the bound...
    assert stat["lead_waits"] == 0 and stat["lead_wait_s"] == 0  # ...and it kept moving
    assert stat["achieved_hz"] > 80
    summary = read_json(run_dir / "summary.json")
    assert summary["metrics"]["lead/max_steps"] > 16  # the debt is reported
    assert summary["final_evaluation"] is None


def test_sync_at_reset_waits_only_between_episodes(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(
        run_dir, "-p", "n_timesteps=600", "--updates-per-step", "2", "--final-eval-episodes", "0"
    )
    actor = processes.actor("robot", "--control-hz", "200", "--sync-at-reset")
    assert wait_exit(learner, 180) == 0
    assert wait_exit(actor, 30) == 0
    stat = read_json(tmp_path / "robot.json")
    assert stat["sync_timeouts"] == 0
    assert 1 <= stat["lead_waits"] <= stat["episodes"]  # one wait per episode end at most
    assert stat["lead_wait_s"] > 0
    rows = [r for r in episodes_rows(run_dir) if r["deterministic"] == "0" and r["cut"] == "0"]
    assert rows and all(int(r["length"]) == 200 for r in rows)


def test_a_waiting_actor_gets_its_credit_from_a_restarted_learner(
    processes: Processes, tmp_path: Path
) -> None:
    """The actor waits with everything it sent acknowledged when the learner dies: the restarted
    learner grants what it restored (its checkpoint and write-ahead log), so the actor goes on."""
    run_dir = tmp_path / "run"
    args = ["-p", "n_timesteps=800", "--updates-per-step", "4", "--checkpoint-every-steps", "100"]
    first = processes.learner(run_dir, *args, "--final-eval-episodes", "0", name="learner-1")
    actor = processes.actor("a0")  # free-running: it waits for the slower learner
    state_file = run_dir / "checkpoint" / "state.json"
    wait_until(lambda: state_file.exists() and read_json(state_file)["num_timesteps"] >= 300, 90, "300 steps")
    first.process.send_signal(signal.SIGKILL)
    first.process.wait(timeout=10)
    time.sleep(2.0)  # the actor is waiting for credit, all it sent acknowledged
    second = processes.learner(run_dir, *args, "--final-eval-episodes", "0", name="learner-2")
    assert wait_exit(second, 180) == 0
    assert wait_exit(actor, 30) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 800 and summary["counters"].get("transport/lost", 0) == 0
    stat = read_json(tmp_path / "a0.json")
    assert stat["max_lead_seen"] <= LEAD and stat["lead_wait_s"] > 2.0
