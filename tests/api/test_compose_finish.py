"""A compose-style run reaches `finished`: the api (external executor) only watches, a learner started
by someone else trains the run to its budget with a real actor, withdraws its liveliness token and
sends its last status on the way out; that late status must not make the learner online again."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from steady_actor.register import assignment_args
from steady_shared.ports import free_port

from .conftest import ApiServer, start_api, wait_until

pytestmark = pytest.mark.timeout(240)

RUN_ID = "compose-finish"
LEARNER_PORT = free_port()


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiServer]:
    server = start_api(
        tmp_path_factory.mktemp("compose"),
        env={"STEADY_EXTERNAL_LEARNER_CONNECT": f'["tcp/127.0.0.1:{LEARNER_PORT}"]'},
    )
    try:
        yield server
    finally:
        server.stop()


def _start(
    module: str, args: list[str], log: Path, env: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", module, *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            start_new_session=True,
        )


def test_a_compose_style_run_finishes(api: ApiServer, admin: httpx.Client, tmp_path: Path) -> None:
    spec = {
        "name": RUN_ID,
        "run_id": RUN_ID,
        "env": "Pendulum-v1",
        "hyperparams": {
            "policy_kwargs": {"net_arch": [16, 16]},
            "buffer_size": 5000,
            "batch_size": 32,
            "learning_starts": 100,
        },
        "total_timesteps": 300,
        "control_hz": 200.0,
    }
    assert admin.post("/api/v1/runs", json=spec).status_code == 201
    assert admin.post(f"/api/v1/runs/{RUN_ID}/start").json()["state"] == "running"
    learner = _start(
        "steady_learner.main",
        [
            "--run-id",
            RUN_ID,
            "--run-dir",
            str(tmp_path / RUN_ID),
            "--zenoh-listen",
            f"tcp/127.0.0.1:{LEARNER_PORT}",
            "--zenoh-connect",
            api.zenoh_endpoint,
            "--torch-threads",
            "1",
            "--publish-every-s",
            "0.5",
            "--final-eval-episodes",  # one episode instead of 10, at the actor's rate
            "1",
            "-p",
            "policy_kwargs=dict(net_arch=[16, 16])",
            "-p",
            "buffer_size=5000",
            "-p",
            "batch_size=32",
            "-p",
            "learning_starts=100",
            "-p",
            "n_timesteps=300",
        ],
        tmp_path / "learner.log",
    )
    actor = None
    try:
        robot = admin.post("/api/v1/users", json={"name": "r", "role": "robot", "run_id": RUN_ID}).json()
        argv = assignment_args(api.url, robot["token"], RUN_ID)
        actor = _start("steady_actor.main", [*argv, "--hello-timeout-s", "90"], tmp_path / "actor.log")
        wait_until(
            lambda: admin.get(f"/api/v1/runs/{RUN_ID}").json()["learner_online"],
            90,
            "the learner to be online",
        )
        assert learner.wait(timeout=150) == 0, (tmp_path / "learner.log").read_text()[-3000:]
        assert actor.wait(timeout=30) == 0, (tmp_path / "actor.log").read_text()[-3000:]

        def finished() -> dict[str, object] | None:
            run: dict[str, object] = admin.get(f"/api/v1/runs/{RUN_ID}").json()
            return run if run["state"] == "finished" else None

        run = wait_until(finished, 20, "the run to be finished after its learner left")
        assert run["learner_online"] is False and run["num_timesteps"] == 300, run
    finally:
        for process in (actor, learner):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait()
