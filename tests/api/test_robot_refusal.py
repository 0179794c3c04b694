"""Issue 16: a run whose robots cannot run it (the env is not on their allow-list, or they cannot
make it) was accepted and stayed "running" while every robot exited 2. The robot now tells the api
why (`POST .../workers/refusal`): the worker shows the reason, a `worker` event carries it, and a
run every registered robot refused fails with that reason, over REST and in `steady runs get`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator

import httpx
import pytest
from steady_cli.main import main as steady

from .conftest import ADMIN_TOKEN, ApiServer, make_run, make_token, start_api, wait_until

pytestmark = [pytest.mark.process, pytest.mark.timeout(180)]
FACTORY = "no_such_robot_package:make"
"""Allowed by this api (STEADY_ALLOWED_ENV_FACTORIES), on no robot, importable nowhere."""


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiServer]:
    server = start_api(
        tmp_path_factory.mktemp("refusal-api"), env={"STEADY_ALLOWED_ENV_FACTORIES": json.dumps([FACTORY])}
    )
    try:
        yield server
    finally:
        server.stop()


def _robot(api: ApiServer, token: str, run_id: str, *extra: str) -> subprocess.CompletedProcess[str]:
    argv = [
        sys.executable,
        "-m",
        "steady_actor.main",
        "--api-url",
        api.url,
        "--run-id",
        run_id,
        "--hello-timeout-s",
        "1",
    ]
    return subprocess.run(
        [*argv, *extra],
        env={**os.environ, "STEADY_TOKEN": token},
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("allow", "refused"),
    [
        ([], "not on this robot's allow-list"),
        (["--allow-env", FACTORY], "cannot import 'no_such_robot_package'"),
    ],
    ids=["allow-list", "cannot-make"],
)
def test_a_run_its_robots_refuse_fails_with_their_reason(
    api: ApiServer, admin: httpx.Client, capsys: pytest.CaptureFixture[str], allow: list[str], refused: str
) -> None:
    run_id = make_run(admin, name=f"refused-{len(allow)}", env=FACTORY, workers=2)["id"]
    assert admin.post(f"/api/v1/runs/{run_id}/start").json()["state"] == "running"
    token = make_token(admin, "robot", run_id, name=f"robots-{len(allow)}")
    first = _robot(api, token, run_id, *allow)
    assert first.returncode == 2, first.stderr[-2000:]
    [worker] = admin.get(f"/api/v1/runs/{run_id}/workers").json()
    assert refused in (worker["refusal"] or ""), worker
    assert admin.get(f"/api/v1/runs/{run_id}").json()["state"] == "running"  # a slot is still open
    second = _robot(api, token, run_id, *allow)
    assert second.returncode == 2
    run = wait_until(
        lambda: (r := admin.get(f"/api/v1/runs/{run_id}").json())["state"] == "failed" and r,
        20,
        "the failure",
    )
    assert run["error"].startswith("every robot refused the run; worker-1: ") and refused in run["error"]
    capsys.readouterr()
    assert steady(["--api-url", api.url, "--token", ADMIN_TOKEN, "runs", "get", run_id]) == 0
    shown = capsys.readouterr().out
    assert "failed" in shown and "every robot refused the run" in shown
    workers = admin.get(f"/api/v1/runs/{run_id}/workers").json()
    assert all(refused in (w["refusal"] or "") for w in workers)


def test_a_robot_cannot_report_for_another_robot(api: ApiServer, admin: httpx.Client) -> None:
    run_id = make_run(admin, name="refusal-identity", workers=2)["id"]
    arm = make_token(admin, "robot", run_id, name="arm", actor_id="worker-0")
    other = make_token(admin, "robot", run_id, name="other", actor_id="worker-1")
    with api.client(arm) as robot:
        assert robot.post(f"/api/v1/runs/{run_id}/workers/register", json={}).status_code == 200
    with api.client(other) as robot:
        forged = robot.post(
            f"/api/v1/runs/{run_id}/workers/refusal", json={"actor_id": "worker-0", "reason": "x"}
        )
        assert forged.status_code == 403, forged.text
        unknown = robot.post(
            f"/api/v1/runs/{run_id}/workers/refusal", json={"actor_id": "nobody", "reason": "x"}
        )
        assert unknown.status_code == 404
        bad = robot.post(
            f"/api/v1/runs/{run_id}/workers/refusal", json={"actor_id": "worker-1", "reason": ""}
        )
        assert bad.status_code == 422
    assert admin.get(f"/api/v1/runs/{run_id}/workers").json()[0]["refusal"] is None
