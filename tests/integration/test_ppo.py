"""PPO and A2C over Zenoh with real processes: a learner and two rollout workers train synchronous
rounds, one weights version per round; a worker killed mid-run is left behind by the straggler policy;
a killed learner resumes at the next version."""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

from steady_launcher.processes import Child, start

from tests.waiting import wait_until

from .conftest import SHORT_FINAL_EVAL, Processes, endpoint, read_json, wait_exit

STEPS = 16
TINY_PPO = [
    "-p",
    "policy_kwargs=dict(net_arch=[16])",
    "-p",
    f"n_steps={STEPS}",
    "-p",
    "n_envs=2",
    "-p",
    "batch_size=32",
    "-p",
    "n_epochs=2",
    "-p",
    "use_sde=True",
]

A2C_STEPS = 5
TINY_A2C = [
    "-p",
    "policy_kwargs=dict(net_arch=[16])",
    "-p",
    f"n_steps={A2C_STEPS}",
    "-p",
    "n_envs=2",
    "-p",
    "use_sde=True",
]


def ppo_learner(
    processes: Processes, run_dir: Path, *args: str, name: str = "learner", algo: str = "ppo"
) -> Child:
    child = start(
        name,
        "steady_learner.main",
        [
            "--algo",
            algo,
            "--run-id",
            "test",
            "--run-dir",
            str(run_dir),
            "--zenoh-listen",
            endpoint(processes.port),
            "--torch-threads",
            "1",
            *(TINY_PPO if algo == "ppo" else TINY_A2C),
            *SHORT_FINAL_EVAL,
            *args,
        ],
        processes.tmp_path / "logs",
    )
    processes.children.append(child)
    return child


def published(run_dir: Path) -> int:
    path = run_dir / "checkpoint" / "published_version"
    try:
        return int(path.read_text())
    except (OSError, ValueError):
        return -1


def test_two_workers_train_one_round_per_version(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    rounds = 4
    # declared spaces (the api's spec field): the model is built before any worker says hello
    spaces = '{"observation": {"low": [-1, -1, -8], "high": [1, 1, 8]}, "action": {"low": [-2], "high": [2]}}'
    learner = ppo_learner(processes, run_dir, "-p", f"n_timesteps={rounds * 2 * STEPS}", "--spaces", spaces)
    actors = [processes.actor(f"w{i}", "--control-hz", "200", "--seed", str(i + 1)) for i in range(2)]
    assert wait_exit(learner, 120) == 0
    for actor in actors:
        assert wait_exit(actor, 30) == 0

    summary = read_json(run_dir / "summary.json")
    counters: dict[str, int] = summary["counters"]
    metrics: dict[str, float] = summary["metrics"]
    assert summary["algorithm"] == "ppo"
    assert summary["num_timesteps"] == rounds * 2 * STEPS
    assert metrics["rollout/rounds"] == rounds and metrics["rollout/last_round_workers"] == 2
    assert summary["n_updates"] == rounds * 2  # n_epochs per round
    for name in ("rollout/stale", "rollout/incomplete", "rollout/oversized", "rollout/stragglers"):
        assert counters.get(name, 0) == 0, (name, counters)
    assert counters.get("transport/lost", 0) == 0 and counters.get("transport/rejected", 0) == 0
    for name in ("train/approx_kl", "train/clip_fraction", "train/explained_variance", "train/std"):
        assert name in metrics, name
    for actor in actors:
        sent: dict[str, Any] = read_json(tmp_path / f"{actor.name}.json")
        versions = sent["weights_versions_installed"]
        # v0, then one new version per round, each exactly one more than the last (the final weights,
        # published after the budget round, may come after the worker stopped)
        assert versions == list(range(len(versions))) and len(versions) >= rounds, (actor.name, versions)
        assert sent["rollouts"] >= rounds, actor.name
        assert sent["heavy_modules_loaded"] == [], actor.name
        assert sent["barrier_waits"] >= rounds - 1, actor.name  # the last wait may end with the stop


def test_a_killed_worker_is_left_behind_after_the_timeout(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    budget = 12 * STEPS
    learner = ppo_learner(
        processes,
        run_dir,
        "-p",
        f"n_timesteps={budget}",
        "--min-workers",
        "1",
        "--rollout-timeout-s",
        "0.5",
    )
    survivor = processes.actor("w0", "--control-hz", "50", "--seed", "1")
    doomed = processes.actor("w1", "--control-hz", "50", "--seed", "2")
    wait_until(lambda: published(run_dir) >= 2, 90, "two rounds with both workers")
    doomed.process.send_signal(signal.SIGKILL)
    doomed.process.wait(timeout=10)
    assert wait_exit(learner, 120) == 0
    assert wait_exit(survivor, 30) == 0

    summary = read_json(run_dir / "summary.json")
    counters: dict[str, int] = summary["counters"]
    metrics: dict[str, float] = summary["metrics"]
    assert summary["num_timesteps"] >= budget
    assert counters["rollout/stragglers"] >= 1
    assert metrics["rollout/last_round_workers"] == 1 and metrics["rollout/last_round_stragglers"] == 1
    # rounds with both workers trained 2 * STEPS steps, the rest STEPS: the counts add up
    assert summary["num_timesteps"] == STEPS * (
        2 * metrics["rollout/rounds"] - counters["rollout/stragglers"]
    )
    sent: dict[str, Any] = read_json(tmp_path / "w0.json")
    versions = sent["weights_versions_installed"]
    # every rollout the survivor contributed was collected with a version it installed (on a loaded
    # machine the first round may train on w1 alone after the 0.5 s deadline, before w0 has v0)
    assert versions == sorted(set(versions)) and len(versions) >= counters["worker/w0/fragments"] >= 1


def test_a_restarted_learner_resumes_at_the_next_version(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    budget = 16 * 2 * STEPS
    args = ["-p", f"n_timesteps={budget}", "--checkpoint-every-steps", str(4 * STEPS)]
    first = ppo_learner(processes, run_dir, *args, name="learner-1")
    actors = [processes.actor(f"w{i}", "--control-hz", "100", "--seed", str(i + 1)) for i in range(2)]
    state_file = run_dir / "checkpoint" / "state.json"

    def checkpointed() -> bool:
        return state_file.exists() and read_json(state_file)["num_timesteps"] >= 4 * STEPS

    wait_until(checkpointed, 90, "a checkpoint")
    first.process.send_signal(signal.SIGKILL)
    first.process.wait(timeout=10)
    at_kill = read_json(state_file)
    published_before_kill = published(run_dir)
    assert at_kill["algorithm"] == "ppo" and at_kill["num_timesteps"] % (2 * STEPS) == 0

    second = ppo_learner(processes, run_dir, *args, name="learner-2")
    assert wait_exit(second, 120) == 0
    for actor in actors:
        assert wait_exit(actor, 60) == 0
    assert f"resumed run test at {at_kill['num_timesteps']} steps" in second.log_path.read_text()
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == budget  # whole rounds of both workers, before and after
    assert summary["weights_version"] > published_before_kill
    assert summary["counters"].get("rollout/incomplete", 0) == 0
    for actor in actors:
        versions = read_json(tmp_path / f"{actor.name}.json")["weights_versions_installed"]
        assert versions == sorted(set(versions)), (actor.name, versions)
        assert any(v > published_before_kill for v in versions), (actor.name, versions)


def test_a2c_workers_train_a_barrier_every_five_steps(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    rounds = 12
    learner = ppo_learner(processes, run_dir, "-p", f"n_timesteps={rounds * 2 * A2C_STEPS}", algo="a2c")
    actors = [processes.actor(f"w{i}", "--control-hz", "200", "--seed", str(i + 1)) for i in range(2)]
    assert wait_exit(learner, 120) == 0
    for actor in actors:
        assert wait_exit(actor, 30) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["algorithm"] == "a2c" and summary["num_timesteps"] == rounds * 2 * A2C_STEPS
    assert summary["metrics"]["rollout/rounds"] == rounds and summary["n_updates"] == rounds
    assert "train/policy_loss" in summary["metrics"]
    assert summary["counters"].get("rollout/stale", 0) == 0
    for actor in actors:
        versions = read_json(tmp_path / f"{actor.name}.json")["weights_versions_installed"]
        assert versions == list(range(len(versions))) and len(versions) >= rounds, (actor.name, versions)
