"""TD3 trains end to end over Zenoh with real processes: the paper's TD3 + gSDE (its exploration std
learned by its own on-policy step and shipped to the robot) and TD3 with the Zoo's Gaussian action
noise; the robot runs the numpy actor only, and the run ends with its final evaluation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from .conftest import Processes, read_json, wait_exit

BUDGET = 600
SHORT_EPISODES = ["--env-kwargs", '{"max_episode_steps": 100}']
CASES = {
    "gsde": ["-p", "use_sde=true", "-p", "train_freq=32", "-p", "gradient_steps=32"],
    "normal": ["-p", "noise_type=normal", "-p", "noise_std=0.2"],
}


@pytest.mark.parametrize("strategy", sorted(CASES))
def test_td3_trains_over_zenoh(processes: Processes, tmp_path: Path, strategy: str) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(
        run_dir,
        "--algo",
        "td3",
        "-p",
        f"n_timesteps={BUDGET}",
        "--final-eval-episodes",
        "2",
        *CASES[strategy],
    )
    actors = [processes.actor(f"a{i}", *SHORT_EPISODES, "--seed", str(i + 1)) for i in range(2)]
    for child in (learner, *actors):
        assert wait_exit(child, 150) == 0, child.name

    summary = read_json(run_dir / "summary.json")
    assert summary["algorithm"] == "td3"
    assert summary["exploration"]["name"] == strategy
    assert summary["num_timesteps"] == BUDGET and summary["counters"].get("transport/lost", 0) == 0
    metrics = summary["metrics"]
    assert metrics["train/n_updates"] > 0
    assert metrics["train/updates_per_step"] == pytest.approx(metrics["train/scheduled_updates_per_step"])
    final = summary["final_evaluation"]
    assert final["complete"] and final["episodes"] == 2 and math.isfinite(final["mean_return"])
    if strategy == "gsde":
        # one std step per 32 rows the policy chose (warm-up rows and those past the budget do not
        # count; the exact count per rollout is tests/learner/td3's); the std moved from exp(-3)
        assert 5 <= metrics["train/sde_updates"] <= BUDGET // 32
        assert metrics["train/std"] != pytest.approx(math.exp(-3.0), rel=1e-7, abs=0)
        assert summary["exploration"]["params"]["sample_freq"] == 32  # SB3: every rollout start
    else:
        assert "train/sde_updates" not in metrics and summary["exploration"]["params"] == {"sigma": 0.2}
    for i in range(2):
        actor = read_json(tmp_path / f"a{i}.json")
        assert actor["exploration"] == strategy and actor["heavy_modules_loaded"] == []
        assert actor["noise_resamples"] > 0
