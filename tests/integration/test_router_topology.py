"""The compose topology as local processes: a steady-router, and learner and actor as Zenoh clients
(the actor also runs a deterministic evaluation episode after each training episode)."""

from pathlib import Path

from steady_launcher.processes import start

from .conftest import Processes, endpoint, read_json, wait_exit


def test_training_through_a_router_with_client_sessions(processes: Processes, tmp_path: Path) -> None:
    router = start(
        "router", "steady_shared.router", ["--listen", endpoint(processes.port)], tmp_path / "logs"
    )
    processes.children.append(router)
    run_dir = tmp_path / "run"
    learner = start(
        "learner",
        "steady_learner.main",
        [
            "--run-id",
            "test",
            "--run-dir",
            str(run_dir),
            "--zenoh-mode",
            "client",
            "--zenoh-connect",
            endpoint(processes.port),
            "--torch-threads",
            "1",
            "-p",
            "policy_kwargs=dict(net_arch=[16])",
            "-p",
            "learning_starts=50",
            "-p",
            "n_timesteps=300",
        ],
        tmp_path / "logs",
    )
    actor = start(
        "a0",
        "steady_actor.main",
        [
            "--run-id",
            "test",
            "--actor-id",
            "a0",
            "--env",
            "Pendulum-v1",
            "--zenoh-mode",
            "client",
            "--zenoh-connect",
            endpoint(processes.port),
            "--summary-file",
            str(tmp_path / "a0.json"),
        ],
        tmp_path / "logs",
    )
    processes.children += [learner, actor]
    assert wait_exit(learner, 120) == 0
    assert wait_exit(actor, 30) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 300
    assert summary["counters"]["transport/transitions"] == read_json(tmp_path / "a0.json")["sent_transitions"]
    assert "eval/return" in summary["metrics"]  # the deterministic evaluation episode reached the learner
