"""Every exploration strategy trains end to end over Zenoh (tiny nets, a few hundred steps) and reports
both smoothness metrics for training and evaluation episodes; the robot-side wrappers run too."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from steady_shared.exploration.strategies import STRATEGIES

from .conftest import Processes, read_json, wait_exit

BUDGET = 300
SHORT_EPISODES = ["--env-kwargs", '{"max_episode_steps": 50}']
WRAPPERS = {
    "ou": ["--wrapper", "continuity_penalty,weight=0.5"],
    "gsde": ["--wrapper", "history", "--wrapper", "time_feature"],
}


@pytest.mark.parametrize("strategy", sorted(STRATEGIES))
def test_strategy_trains_and_reports_smoothness(processes: Processes, tmp_path: Path, strategy: str) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(
        run_dir,
        "--exploration",
        strategy,
        "-p",
        f"n_timesteps={BUDGET}",
        "--eval-every-steps",
        str(BUDGET),
        "--eval-episodes",
        "2",
        "--train-mode",
        "episodic",
        "-p",
        "train_freq=[1, episode]",
        "-p",
        "gradient_steps=-1",
    )
    wrappers = WRAPPERS.get(strategy, [])
    trainer = processes.actor("a0", *SHORT_EPISODES, *wrappers, "--sync-at-reset", "--seed", "1")
    evaluator = processes.actor("e0", *SHORT_EPISODES, *wrappers, "--role", "eval", "--seed", "2")
    for child in (learner, trainer, evaluator):
        assert wait_exit(child, 120) == 0, child.name

    summary = read_json(run_dir / "summary.json")
    assert summary["exploration"]["name"] == strategy
    assert summary["num_timesteps"] == BUDGET and summary["counters"].get("transport/lost", 0) == 0
    smooth = summary["smoothness"]
    assert smooth["train"]["episodes"] == BUDGET // 50 and smooth["eval"]["episodes"] == 2
    for kind in ("train", "eval"):
        assert smooth[kind]["continuity_cost"] >= 0 and smooth[kind]["mean_abs_action_diff"] >= 0
    assert set(smooth["actors"]) == {"a0", "e0"}
    assert [e["num_timesteps"] for e in summary["evaluations"]] == [BUDGET]

    with (run_dir / "episodes.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    train = [r for r in rows if r["deterministic"] == "0"]
    evals = [r for r in rows if r["deterministic"] == "1"]
    assert len(train) == BUDGET // 50 and len(evals) == 2
    assert all(r["actor_id"] == "e0" and r["eval_at_step"] == str(BUDGET) for r in evals)
    assert all(int(r["weights_timesteps"]) == BUDGET for r in evals)
    for row in rows:
        total = float(row["reward_primary"]) - float(row["reward_penalty"])
        assert total == pytest.approx(float(row["episode_return"]), rel=1e-6, abs=1e-6)
    if strategy == "ou":
        assert all(float(r["reward_penalty"]) > 0 for r in train[1:])
    else:
        assert all(float(r["reward_penalty"]) == 0 for r in rows)

    actor = read_json(tmp_path / "a0.json")
    assert actor["exploration"] == strategy and actor["heavy_modules_loaded"] == []
    if strategy != "none":
        assert actor["noise_resamples"] > 0
    assert read_json(tmp_path / "e0.json")["evaluations_run"] == 1


def test_a_budget_that_cuts_an_episode_still_trains_it_and_scores_the_final_weights(
    processes: Processes, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    budget = 230  # the fifth 50-step episode is cut after 30 steps
    learner = processes.learner(
        run_dir,
        "-p",
        f"n_timesteps={budget}",
        "-p",
        "learning_starts=0",
        "--eval-every-steps",
        str(budget),
        "--eval-episodes",
        "1",
        "--final-eval-timeout-s",
        "600",
        "--train-mode",
        "episodic",
        "-p",
        "train_freq=[1, episode]",
        "-p",
        "gradient_steps=-1",
    )
    trainer = processes.actor("a0", *SHORT_EPISODES, "--sync-at-reset")
    evaluator = processes.actor("e0", *SHORT_EPISODES, "--role", "eval")
    for child in (learner, trainer, evaluator):
        assert wait_exit(child, 120) == 0, child.name  # no wait for the final-evaluation timeout
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == budget and summary["n_updates"] == budget
    assert [e["num_timesteps"] for e in summary["evaluations"]] == [budget]
