"""The compose topology as local processes: a steady-router, and learner and actor as Zenoh clients
(the actor also runs a deterministic evaluation episode after each training episode); and the same
across two routers meshed as across sites (`steady-router --connect`), the actor on the second."""

from pathlib import Path

import pytest
from steady_launcher.processes import start
from steady_shared.ports import free_port

from .conftest import Processes, endpoint, read_json, wait_exit


@pytest.mark.parametrize("routers", [1, 2])
def test_training_through_routers_with_client_sessions(
    processes: Processes, tmp_path: Path, routers: int
) -> None:
    logs, router_endpoint = tmp_path / "logs", endpoint(processes.port)
    router = start("router", "steady_shared.zenoh.router", ["--listen", router_endpoint], logs)
    processes.children.append(router)
    client = ["--zenoh-mode", "client", "--zenoh-connect", router_endpoint]
    actor_client = client
    if routers == 2:  # the actor's site router, meshed to the learner's
        site_endpoint = endpoint(free_port())
        site = ["--listen", site_endpoint, "--connect", router_endpoint]
        processes.children.append(start("site-router", "steady_shared.zenoh.router", site, logs))
        actor_client = ["--zenoh-mode", "client", "--zenoh-connect", site_endpoint]
    run_dir = tmp_path / "run"
    learner_args = [
        "--run-id",
        "test",
        "--torch-threads",
        "1",
        "-p",
        "learning_starts=50",
        "-p",
        "n_timesteps=300",
    ]
    learner_args += ["-p", "policy_kwargs=dict(net_arch=[16])", "--run-dir", str(run_dir), *client]
    learner = start("learner", "steady_learner.main", learner_args, logs)
    actor_args = [
        "--run-id",
        "test",
        "--actor-id",
        "a0",
        "--env",
        "Pendulum-v1",
        "--eval-every-episodes",
        "1",
        "--eval-episodes",
        "1",
    ]
    actor_args += ["--summary-file", str(tmp_path / "a0.json"), *actor_client]
    actor = start("a0", "steady_actor.main", actor_args, logs)
    processes.children += [learner, actor]
    assert wait_exit(learner, 120) == 0
    assert wait_exit(actor, 30) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 300
    assert summary["counters"]["transport/transitions"] == read_json(tmp_path / "a0.json")["sent_transitions"]
    assert "eval/return" in summary["metrics"]  # the deterministic evaluation episode reached the learner
