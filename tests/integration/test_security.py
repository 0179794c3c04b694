"""A short SAC training run with Zenoh security on: a secured steady-router, and learner and actor
as clients that each got one setting, STEADY_ZENOH_SECURITY (the actor's password from the api's
hand-out variable, STEADY_ZENOH_PASSWORD)."""

import shutil
from pathlib import Path

import pytest
from steady_launcher.processes import start
from steady_shared.zenoh.certs import generate
from steady_shared.zenoh.security import parse_user_lines

from .conftest import Processes, endpoint, read_json, wait_exit

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="steady-certs needs openssl")


def test_training_runs_with_zenoh_security_on(processes: Processes, tmp_path: Path) -> None:
    secrets = tmp_path / "secrets"
    generate(secrets, robots=1, router_names=("127.0.0.1",))
    password = parse_user_lines(secrets / "router" / "users.txt")["worker-0"]
    logs, router_endpoint = tmp_path / "logs", endpoint(processes.port)
    router = start(
        "router",
        "steady_shared.zenoh.router",
        ["--listen", router_endpoint],
        logs,
        {"STEADY_ZENOH_SECURITY": str(secrets / "router")},
    )
    processes.children.append(router)
    client = ["--zenoh-mode", "client", "--zenoh-connect", router_endpoint]
    run_dir = tmp_path / "run"
    learner_args = ["--run-id", "test", "--torch-threads", "1", "-p", "learning_starts=50"]
    learner_args += ["-p", "n_timesteps=300", "-p", "policy_kwargs=dict(net_arch=[16])"]
    learner = start(
        "learner",
        "steady_learner.main",
        [*learner_args, "--run-dir", str(run_dir), *client],
        logs,
        {"STEADY_ZENOH_SECURITY": str(secrets / "learner")},
    )
    actor_args = ["--run-id", "test", "--actor-id", "worker-0", "--env", "Pendulum-v1"]
    actor = start(
        "worker-0",
        "steady_actor.main",
        [*actor_args, "--summary-file", str(tmp_path / "a0.json"), *client],
        logs,
        {
            "STEADY_ZENOH_SECURITY": str(secrets / "robot"),
            "STEADY_ZENOH_USER": "worker-0",
            "STEADY_ZENOH_PASSWORD": password,
        },
    )
    processes.children += [learner, actor]
    assert wait_exit(learner, 120) == 0
    assert wait_exit(actor, 30) == 0
    summary = read_json(run_dir / "summary.json")
    assert summary["num_timesteps"] == 300
    assert summary["counters"]["transport/transitions"] == read_json(tmp_path / "a0.json")["sent_transitions"]
    assert "secured by" in (logs / "router.log").read_text()
