"""Registration hands a robot its Zenoh credentials when Zenoh security is on, over HTTPS that the
robot verifies, and a compose-style run trains through a secured router: the api, an external
learner and a robot that joined with only the api URL, its token and STEADY_ZENOH_SECURITY (a
folder with the CA alone)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from pydantic import ValidationError
from steady_actor.register import RegistrationError, register, tls_context
from steady_api.settings import ApiSettings
from steady_shared.ports import free_port
from steady_shared.zenoh.certs import HTTPS_CERT_FILE, HTTPS_KEY_FILE, generate
from steady_shared.zenoh.security import parse_user_lines

from .conftest import ADMIN_TOKEN, ApiServer, make_token, start_api, wait_until

pytestmark = [
    pytest.mark.timeout(240),
    pytest.mark.skipif(shutil.which("openssl") is None, reason="steady-certs needs openssl"),
]

ROUTER = f"tcp/127.0.0.1:{free_port()}"
TINY = {"policy_kwargs": {"net_arch": [16]}, "buffer_size": 5000, "batch_size": 32, "learning_starts": 50}


def _start(module: str, args: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", module, *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **env},
            start_new_session=True,
        )


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.kill()
        process.wait()


@pytest.fixture(scope="module")
def secrets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("secrets")
    generate(out, robots=4, router_names=("127.0.0.1",))
    return out


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory, secrets: Path) -> Iterator[ApiServer]:
    root = tmp_path_factory.mktemp("secured-api")
    router = _start(
        "steady_shared.zenoh.router",
        ["--listen", ROUTER],
        root / "router.log",
        {"STEADY_ZENOH_SECURITY": str(secrets / "router")},
    )
    try:
        server = start_api(
            root,
            ca_file=secrets / "ca" / "ca.pem",
            env={
                "STEADY_TLS_CERT": str(secrets / "api" / HTTPS_CERT_FILE),
                "STEADY_TLS_KEY": str(secrets / "api" / HTTPS_KEY_FILE),
                "STEADY_ZENOH_SECURITY": str(secrets / "api"),
                "STEADY_ZENOH_MODE": "client",
                "STEADY_ZENOH_CONNECT": json.dumps([ROUTER]),
                "STEADY_ZENOH_LISTEN": "[]",
                "STEADY_EXTERNAL_LEARNER_CONNECT": json.dumps([ROUTER]),
                "STEADY_ACTOR_ZENOH_MODE": "client",
                "STEADY_ACTOR_ZENOH_LISTEN": "[]",
            },
        )
        try:
            yield server
        finally:
            server.stop()
    finally:
        _stop(router)


def _run(admin: httpx.Client, run_id: str, workers: int = 1) -> None:
    spec = {"name": run_id, "run_id": run_id, "env": "Pendulum-v1", "hyperparams": TINY, "workers": workers}
    spec |= {"total_timesteps": 300, "control_hz": 200.0}
    assert admin.post("/api/v1/runs", json=spec).status_code == 201


def test_security_needs_the_external_executor() -> None:
    with pytest.raises(ValidationError, match="STEADY_EXECUTOR=external"):
        ApiSettings(zenoh_security="/secrets/api", executor="local")
    assert ApiSettings(zenoh_security="/secrets/api", executor="external").zenoh_security == "/secrets/api"


@pytest.mark.process  # steady-certs runs openssl
def test_passwords_are_never_served_over_plain_http_beyond_loopback(secrets: Path) -> None:
    """Issue 15 item 7: in compose the robots fetched their Zenoh password from http://api:8000."""
    api_folder = str(secrets / "api")
    with pytest.raises(ValidationError, match="would send the passwords in clear"):
        ApiSettings(zenoh_security=api_folder, executor="external", host="0.0.0.0")
    cert, key = secrets / "api" / HTTPS_CERT_FILE, secrets / "api" / HTTPS_KEY_FILE
    https = ApiSettings(
        zenoh_security=api_folder, executor="external", host="0.0.0.0", tls_cert=cert, tls_key=key
    )
    assert https.tls_cert == cert
    with pytest.raises(ValidationError, match="go together"):
        ApiSettings(tls_cert=cert)
    with pytest.raises(ValidationError, match="not a readable file"):
        ApiSettings(tls_cert=cert, tls_key=secrets / "missing.pem")
    # the robot's side: with security on it refuses an http api that is not on its own loopback
    with pytest.raises(RegistrationError, match="over plain HTTP") as refused:
        tls_context("http://api:8000", None, secured=True)
    assert not refused.value.retry
    assert tls_context("http://127.0.0.1:8000", None, secured=True) is None
    assert tls_context("http://api:8000", None, secured=False) is None


def test_robots_verify_the_apis_certificate(
    api: ApiServer, admin: httpx.Client, secrets: Path, tmp_path: Path
) -> None:
    """The api serves HTTPS with steady-certs' certificate: a robot trusting the deployment's CA
    registers; one trusting another CA, or the system's CAs, is refused for good (no password)."""
    _run(admin, "tls", workers=1)
    token = make_token(admin, "robot", "tls", name="r-tls", actor_pool=["worker-0"])
    other = tmp_path / "other"
    generate(other, robots=0, router_names=("127.0.0.1",))
    for ca_file in (str(other / "ca" / "ca.pem"), None):
        context = tls_context(api.url, ca_file, secured=True)
        with pytest.raises(RegistrationError, match="failed certificate verification") as failed:
            register(api.url, token, "tls", context=context, timeout_s=10)
        assert not failed.value.retry
    plain = api.url.replace("https://", "http://")
    with pytest.raises(RegistrationError, match="cannot reach"):
        register(plain, token, "tls", timeout_s=10)
    assert admin.get("/api/v1/runs/tls/workers").json() == []  # nothing registered so far
    context = tls_context(api.url, str(secrets / "robot" / "ca.pem"), secured=True)
    assignment = register(api.url, token, "tls", context=context, timeout_s=10)
    assert assignment["zenoh"]["user"] == "worker-0" and assignment["zenoh"]["password"]


def test_compose_setup_verifies_the_https_api(api: ApiServer, secrets: Path, tmp_path: Path) -> None:
    """compose.secure.yaml's setup reaches the api over HTTPS with STEADY_API_CA, and refuses an api
    whose certificate another CA signed."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "deploy" / "compose_setup.py"
    spec = importlib.util.spec_from_file_location("compose_setup_https", path)
    assert spec is not None and spec.loader is not None
    setup = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(setup)
    trusted = setup.Api(api.url, ADMIN_TOKEN, ca_file=str(secrets / "robot" / "ca.pem"))
    trusted.wait_ready(10)
    status, me = trusted.call("GET", "/api/v1/me")
    assert status == 200 and me["role"] == "admin"  # over TLS verified against the deployment's CA
    other = tmp_path / "other"
    generate(other, robots=0, router_names=("127.0.0.1",))
    untrusted = setup.Api(api.url, "x", ca_file=str(other / "ca" / "ca.pem"))
    with pytest.raises(setup.SetupError, match="was not ready"):
        untrusted.wait_ready(2)


def test_registration_hands_out_the_actors_zenoh_login(
    api: ApiServer, admin: httpx.Client, secrets: Path
) -> None:
    _run(admin, "login", workers=2)
    token = make_token(admin, "robot", "login", name="r-login", actor_pool=["worker-0", "arm-7"])
    with api.client(token) as robot:
        assignment = robot.post("/api/v1/runs/login/workers/register", json={}).json()
        refused = robot.post("/api/v1/runs/login/workers/register", json={"actor_id": "arm-7"})
    password = parse_user_lines(secrets / "api" / "robots.txt")["worker-0"]
    assert assignment["actor_id"] == "worker-0"
    assert assignment["zenoh"]["user"] == "worker-0" and assignment["zenoh"]["password"] == password
    argv = assignment["argv"]
    assert argv[argv.index("--zenoh-user") + 1] == "worker-0" and password not in argv
    assert refused.status_code == 409 and "no Zenoh credentials for actor arm-7" in refused.json()["detail"]
    slots = [w["actor_id"] for w in admin.get("/api/v1/runs/login/workers").json()]
    assert slots == ["worker-0"]  # the refused actor took no slot


def test_one_robot_token_cannot_register_as_another_robot(api: ApiServer, admin: httpx.Client) -> None:
    """Issue 15: any robot token of a run registered as worker-1 and was handed worker-1's Zenoh
    password, a login valid in every run. With Zenoh security a robot token names its actor ids: one
    (actor_id) or a pool the operator names (actor_pool). It registers only as those; an id another
    token of the run registered, or one bound to another token anywhere, is refused before any slot
    is taken; a token that names none is refused."""
    _run(admin, "identity", workers=4)
    arm = make_token(admin, "robot", "identity", name="arm", actor_id="worker-3")
    fleet = make_token(
        admin, "robot", "identity", name="fleet", actor_pool=["worker-1", "worker-2", "worker-3", "w-9"]
    )
    other = make_token(admin, "robot", "identity", name="other", actor_pool=["worker-1"])
    anyone = make_token(admin, "robot", "identity", name="anyone")
    register = "/api/v1/runs/identity/workers/register"
    with api.client(arm) as robot:
        assert robot.get("/api/v1/me").json()["actor_id"] == "worker-3"
        refused = robot.post(register, json={"actor_id": "worker-1"})
        assert refused.status_code == 403 and "belongs to actor worker-3" in refused.json()["detail"]
        own = robot.post(register, json={}).json()
        assert own["actor_id"] == "worker-3" and own["zenoh"]["user"] == "worker-3"
    with api.client(other) as robot:
        assert robot.get("/api/v1/me").json()["actor_pool"] == ["worker-1"]
        assert robot.post(register, json={}).json()["actor_id"] == "worker-1"  # its pool's first id
    with api.client(fleet) as robot:
        first_free = robot.post(register, json={}).json()  # worker-1 is registered: the next one
        assert first_free["actor_id"] == "worker-2" and first_free["zenoh"]["user"] == "worker-2"
        for actor_id, status, reason in [
            ("worker-1", 409, "held by another robot token"),
            ("worker-3", 409, "held by another robot token"),
            ("w-9", 409, "no Zenoh credentials for actor w-9"),
            ("worker-0", 403, "not in this robot token's actor_pool"),
        ]:
            answer = robot.post(register, json={"actor_id": actor_id})
            assert answer.status_code == status and reason in answer.json()["detail"], (actor_id, answer.text)
            assert "password" not in answer.text
    with api.client(anyone) as robot:
        answer = robot.post(register, json={})
        assert answer.status_code == 403 and "names its actor ids" in answer.json()["detail"]
    slots = [w["actor_id"] for w in admin.get("/api/v1/runs/identity/workers").json()]
    assert sorted(slots) == ["worker-1", "worker-2", "worker-3"]
    # worker-3 is bound to the arm's token: no other token of any run receives its login
    _run(admin, "identity-2", workers=2)
    with api.client(make_token(admin, "robot", "identity-2", name="thief", actor_pool=["worker-3"])) as robot:
        answer = robot.post("/api/v1/runs/identity-2/workers/register", json={})
        assert (
            answer.status_code == 409 and "belongs to another robot token ('arm')" in answer.json()["detail"]
        )
    assert admin.get("/api/v1/runs/identity-2/workers").json() == []
    for bad in (
        {"name": "op", "role": "operator", "actor_id": "worker-0"},
        {"name": "op", "role": "operator", "actor_pool": ["worker-0"]},
        {"name": "r", "role": "robot", "run_id": "identity", "actor_id": "w", "actor_pool": ["w"]},
        {"name": "r", "role": "robot", "run_id": "identity", "actor_pool": ["w", "w"]},
        {"name": "r", "role": "robot", "run_id": "identity", "actor_pool": []},
        {"name": "r", "role": "robot", "run_id": "identity", "actor_pool": ["../x"]},
    ):
        assert admin.post("/api/v1/users", json=bad).status_code == 422, bad


def test_a_run_trains_through_the_secured_router(
    api: ApiServer, admin: httpx.Client, secrets: Path, tmp_path: Path
) -> None:
    run_id = "secured"
    _run(admin, run_id)
    assert admin.post(f"/api/v1/runs/{run_id}/start").json()["state"] == "running"
    learner_args = ["--run-id", run_id, "--run-dir", str(tmp_path / run_id), "--torch-threads", "1"]
    learner_args += ["--zenoh-mode", "client", "--zenoh-connect", ROUTER, "--publish-every-s", "0.5"]
    learner_args += ["--final-eval-episodes", "1"]  # one episode instead of 10, at the actor's rate
    for name, value in {**TINY, "policy_kwargs": "dict(net_arch=[16])", "n_timesteps": 300}.items():
        learner_args += ["-p", f"{name}={value}"]
    learner = _start(
        "steady_learner.main",
        learner_args,
        tmp_path / "learner.log",
        {"STEADY_ZENOH_SECURITY": str(secrets / "learner")},
    )
    token = make_token(admin, "robot", run_id, name="r-secured", actor_pool=["worker-0"])
    actor = _start(
        "steady_actor.main",
        ["--api-url", api.url, "--run-id", run_id, "--hello-timeout-s", "90"],
        tmp_path / "actor.log",
        {"STEADY_TOKEN": token, "STEADY_ZENOH_SECURITY": str(secrets / "robot")},
    )
    try:
        assert learner.wait(timeout=150) == 0, (tmp_path / "learner.log").read_text()[-3000:]
        assert actor.wait(timeout=30) == 0, (tmp_path / "actor.log").read_text()[-3000:]

        def finished() -> dict[str, object] | None:
            run: dict[str, object] = admin.get(f"/api/v1/runs/{run_id}").json()
            return run if run["state"] == "finished" else None

        run = wait_until(finished, 20, "the run to be finished after its learner left")
        assert run["num_timesteps"] == 300, run
        workers = admin.get(f"/api/v1/runs/{run_id}/workers").json()
        assert [w["actor_id"] for w in workers] == ["worker-0"] and workers[0]["steps"] > 0, workers
    finally:
        _stop(actor)
        _stop(learner)
