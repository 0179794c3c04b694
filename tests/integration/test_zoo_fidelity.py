"""A Zoo entry means what it means in the Zoo (issue 14): the installed rl_zoo3 wheel's own SAC entry
for Pendulum, which has no use_sde, trains with Gaussian noise as SB3 would; and a normalize run's
checkpoint is evaluated by plain SB3 through its vecnormalize.pkl."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gymnasium as gym
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from .conftest import Processes, read_json, wait_exit


def zoo_file(algo: str) -> Path:
    found = importlib.util.find_spec("rl_zoo3")
    if found is None or not found.submodule_search_locations:
        pytest.skip("rl_zoo3 is not installed (make setup installs it)")
    return Path(next(iter(found.submodule_search_locations))) / "hyperparams" / f"{algo}.yml"


def test_the_zoos_sac_pendulum_entry_without_use_sde_trains_with_gaussian_noise(
    processes: Processes, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    zoo = zoo_file("sac")
    assert "use_sde" not in zoo.read_text().split("Pendulum-v1:")[1].split("\n\n")[0]  # the real entry
    learner = processes.learner(
        run_dir,
        "--hyperparams",
        str(zoo),
        "--env-id",
        "Pendulum-v1",
        "-p",
        "n_timesteps=300",
        "--final-eval-episodes",
        "0",
    )
    actor = processes.actor("a0")
    assert wait_exit(learner, 120) == 0
    assert wait_exit(actor, 30) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["exploration"]["name"] == "gaussian"
    assert read_json(tmp_path / "a0.json")["exploration"] == "gaussian"
    model = SAC.load(run_dir / "checkpoint" / "model.zip", device="cpu")
    assert model.use_sde is False  # SB3's own reading of the checkpoint agrees
    log = (tmp_path / "logs" / "learner.log").read_text()
    assert "exploration gaussian: the hyperparameters' use_sde is false (SB3's default)" in log


def test_a_normalize_run_is_evaluated_by_plain_sb3_through_its_vecnormalize_pkl(
    processes: Processes, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(
        run_dir, "-p", "n_timesteps=400", "-p", "normalize=True", "--final-eval-episodes", "1"
    )
    actor = processes.actor("a0")
    assert wait_exit(learner, 120) == 0
    assert wait_exit(actor, 30) == 0
    checkpoint = run_dir / "checkpoint"
    venv = VecNormalize.load(
        str(checkpoint / "vecnormalize.pkl"), DummyVecEnv([lambda: Monitor(gym.make("Pendulum-v1"))])
    )
    venv.training, venv.norm_reward = False, False  # as RL Zoo's enjoy does
    assert venv.obs_rms.count == pytest.approx(400, abs=1)  # the statistics of the 400 stored steps
    model = SAC.load(checkpoint / "model.zip", env=venv, device="cpu")
    mean, _ = evaluate_policy(model, venv, n_eval_episodes=1, deterministic=True)
    assert -2000 < mean <= 0  # a real Pendulum return, from SB3's evaluation loop alone
    assert read_json(run_dir / "summary.json")["final_evaluation"]["complete"]
