"""The robot decides what it runs. An Assignment asking for an env factory, an import or a wrapper
that the robot does not list, or for a flag registration may not forward, is refused by the actor
(exit 2 with the reason) even when the api is bypassed; the api refuses the same run early with a
422 naming the field. A normal Pendulum assignment still starts, with the token from the
environment or a file (never the command line)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import httpx
import pytest
from steady_actor.allowlist import AllowList, AssignmentRefused
from steady_actor.register import assignment_args

from .conftest import ApiServer, make_run, make_token

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


class FakeApi:
    """An api that answers every registration with the argv a test sets (as a hostile api would)."""

    def __init__(self) -> None:
        self.argv: list[str] = []
        self.authorization: list[str] = []
        self.paths: list[str] = []
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                self.rfile.read(int(self.headers.get("content-length", 0)))
                fake.authorization.append(self.headers.get("authorization", ""))
                fake.paths.append(self.path)
                body = json.dumps({"argv": fake.argv}).encode()
                self.send_response(200)
                self.send_header("content-type", "application/json")
                self.send_header("content-length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: Any) -> None:
                return None

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}"

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def fake_api() -> Iterator[FakeApi]:
    fake = FakeApi()
    try:
        yield fake
    finally:
        fake.close()


def _actor(args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    environ = {k: v for k, v in os.environ.items() if not k.startswith("STEADY_")}
    return subprocess.run(
        [sys.executable, "-m", "steady_actor.main", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env={**environ, **(env or {})},
        stdin=subprocess.DEVNULL,
    )


BASE = ["--run-id", "r1", "--actor-id", "a1"]


@pytest.mark.process
def test_a_code_running_assignment_is_refused_by_the_robot(fake_api: FakeApi, tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    fake_api.argv = [*BASE, "--env", "os:system", "--env-kwargs", json.dumps({"command": f"touch {marker}"})]
    done = _actor(["--api-url", fake_api.url, "--run-id", "r1"], env={"STEADY_TOKEN": "stdy_env"})
    assert done.returncode == 2, done.stdout + done.stderr
    assert "refuses the assignment: env factory 'os:system' is not on this robot's allow-list" in done.stderr
    assert not marker.exists()
    # the registration, then the refusal the robot reports (issue 16), both with the environment's token
    assert fake_api.authorization == ["Bearer stdy_env", "Bearer stdy_env"]
    assert fake_api.paths == ["/api/v1/runs/r1/workers/register", "/api/v1/runs/r1/workers/refusal"]


@pytest.mark.parametrize(
    ("extra", "reason"),
    [
        (["--env", "os:system"], "env factory 'os:system' is not on this robot's allow-list"),
        (["--env", "Pendulum-v1", "--env-import", "os"], "env import 'os' is not on this robot's allow-list"),
        (["--env", "Pendulum-v1", "--wrapper", "os:system"], "wrapper 'os:system' is not on this robot's"),
        (["--env", "Pendulum-v1", "--wrapper", "nope"], "unknown wrapper"),
        (["--env", "Pendulum-v1", "--summary-file", "/etc/x"], "the api may not set --summary-file"),
        (["--env", "Pendulum-v1", "--zenoh-config", "/tmp/c.json5"], "the api may not set --zenoh-config"),
        (["--env", "Pendulum-v1", "--allow-env", "os:system"], "the api may not set --allow-env"),
        (["--env", "Pendulum-v1", "--summary=/x"], "the api may not set --summary"),
        (["--env", "Pendulum-v1", "--seed", "--summary-file=/x"], "not a value"),
        (["--env", "Pendulum-v1", "stray"], "unexpected argument 'stray'"),
        # a registered id whose env is the one its kwargs name (shimmy imports it): never by default
        (["--env", "GymV26Environment-v0"], "it makes whatever env its arguments name"),
        (["--env", "GymV21Environment-v0"], "it makes whatever env its arguments name"),
        (
            ["--env", "Pendulum-v1", "--env-kwargs", '{"env_id": "os:system"}'],
            "env_kwargs.env_id is 'os:system'",
        ),
        (["--env", "Pendulum-v1", "--env-kwargs", '{"a": [{"b": " m.x : Y "}]}'], "env_kwargs.a[0].b"),
        (["--env", "Pendulum-v1", "--env-kwargs", "[1]"], "must be a JSON object"),
        (["--env", "Pendulum-v1", "--env-kwargs", "{nope"], "not JSON"),
    ],
)
def test_the_registration_path_checks_every_flag(fake_api: FakeApi, extra: list[str], reason: str) -> None:
    fake_api.argv = [*BASE, *extra]
    with pytest.raises(AssignmentRefused) as refused:
        assignment_args(fake_api.url, "stdy_t", "r1", allow=AllowList())
    assert reason in str(refused.value)


def test_the_robot_extends_its_own_list(fake_api: FakeApi, tmp_path: Path) -> None:
    fake_api.argv = [*BASE, "--env", "my_robot.env:make", "--env-import", "my_robot", "--wrapper", "m:W"]
    with pytest.raises(AssignmentRefused):
        assignment_args(fake_api.url, "stdy_t", "r1", allow=AllowList.gather(environ={}))
    by_flags = AllowList.gather(
        envs=["my_robot.env:make"], imports=["my_robot"], wrappers=["m:W"], environ={}
    )
    assert assignment_args(fake_api.url, "stdy_t", "r1", allow=by_flags) == fake_api.argv
    environ = {
        "STEADY_ACTOR_ALLOW_ENVS": "my_robot.env:make, other:make",
        "STEADY_ACTOR_ALLOW_IMPORTS": "my_robot",
        "STEADY_ACTOR_ALLOW_WRAPPERS": "m:W",
    }
    assert assignment_args(fake_api.url, "stdy_t", "r1", allow=AllowList.gather(environ=environ))
    listed = tmp_path / "allow.json"
    entries = {"envs": ["my_robot.env:make"], "imports": ["my_robot"], "wrappers": ["m:W"]}
    listed.write_text(json.dumps(entries))
    assert assignment_args(fake_api.url, "stdy_t", "r1", allow=AllowList.gather(file=listed, environ={}))
    listed.write_text(json.dumps({"envs": "my_robot.env:make"}))
    with pytest.raises(ValueError, match="must be a list of strings"):
        AllowList.gather(file=listed, environ={})


def test_the_api_refuses_the_same_runs_early(admin: httpx.Client) -> None:
    cases: list[tuple[dict[str, Any], list[str | int]]] = [
        ({"env": "os:system", "env_kwargs": {"command": "id"}}, ["body", "env"]),
        ({"env_imports": ["os"]}, ["body", "env_imports", 0]),
        ({"wrappers": ["history", "os:system"]}, ["body", "wrappers", 1]),
    ]
    for patch, loc in cases:
        response = admin.post("/api/v1/runs", json={"name": "evil", "env": "Pendulum-v1", **patch})
        assert response.status_code == 422, response.text
        entry = response.json()["detail"][0]
        assert entry["loc"] == loc and "not allowed" in entry["msg"], entry
    before = admin.get("/api/v1/runs").json()["total"]
    code_paths: list[tuple[dict[str, Any], list[str | int], str]] = [
        ({"env": "GymV26Environment-v0", "env_kwargs": {"env_id": "m:E"}}, ["body", "env"], "its arguments"),
        ({"env_kwargs": {"env_id": "subprocess:Popen"}}, ["body", "env_kwargs"], "names code"),
        ({"wrappers": ["history,x=__import__"]}, ["body", "wrappers", 0], "takes no key 'x'"),
        ({"wrappers": ["continuity_penalty,weight=os"]}, ["body", "wrappers", 0], "weight"),
    ]
    for patch, loc, words in code_paths:
        response = admin.post("/api/v1/runs", json={"name": "evil", "env": "Pendulum-v1", **patch})
        assert response.status_code == 422, response.text
        assert any(e["loc"] == loc and words in e["msg"] for e in response.json()["detail"]), response.text
    assert admin.get("/api/v1/runs").json()["total"] == before  # nothing was created
    fine = make_run(admin, name="fine", wrappers=["history", "continuity_penalty,weight=0.5"])
    assert fine["state"] == "created"


def test_an_env_no_robot_could_make_is_refused_at_create(admin: httpx.Client) -> None:
    """Issue 16: a run whose env id no robot can make was accepted, then stayed running while every
    robot exited 2. The api refuses a gymnasium id it does not know (naming the close ones), unless
    the run names env_imports that could register it on the robot, or it is a PyBullet id (the
    robot's [bullet] extra registers those)."""
    before = admin.get("/api/v1/runs").json()["total"]
    response = admin.post("/api/v1/runs", json={"name": "typo", "env": "Pendulum-v9"})
    assert response.status_code == 422, response.text
    [entry] = response.json()["detail"]
    assert entry["loc"] == ["body", "env"] and "no gymnasium env 'Pendulum-v9' is registered" in entry["msg"]
    assert "known: Pendulum-v1" in entry["msg"] and "env_imports" in entry["msg"]
    assert admin.get("/api/v1/runs").json()["total"] == before
    assert make_run(admin, name="bullet", env="HalfCheetahBulletEnv-v0")["state"] == "created"


def test_a_normal_pendulum_run_still_starts(api: ApiServer, admin: httpx.Client, tmp_path: Path) -> None:
    run_id = make_run(admin, name="pendulum", workers=3, wrappers=["history"])["id"]
    token = make_token(admin, "robot", run_id, name="pendulum-robot")
    token_file = tmp_path / "token"
    token_file.write_text(token + "\n")
    local = ["--hello-timeout-s", "1"]  # no learner: past the allow-list, the env is made, the hello waits
    for args, env in [
        (["--api-url", api.url, "--run-id", run_id, *local], {"STEADY_TOKEN": token}),
        (["--api-url", api.url, "--run-id", run_id, "--token-file", str(token_file), *local], {}),
    ]:
        done = _actor(args, env)
        assert done.returncode == 3, done.stdout + done.stderr
        assert "no learner answered" in done.stderr and "refuses" not in done.stderr
        assert "--token is visible" not in done.stderr
    done = _actor(["--api-url", api.url, "--token", token, "--run-id", run_id, *local])
    assert done.returncode == 3 and "warning: --token is visible to every user" in done.stderr, done.stderr
    workers = admin.get(f"/api/v1/runs/{run_id}/workers").json()
    assert len(workers) == 3
