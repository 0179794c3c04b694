"""Compose's `setup` service (deploy/compose_setup.py) against a real api, and how a compose robot's
registration ends: the run from the spec file is created and started, a robot token and the
learner's command are written, a second `up` reuses them, a run that is over is an error; robots
register through the api with slots and noise seeds of their own, and an api refusal for good exits 2
(the status deploy/compose_robot.sh turns into "do not restart")."""

from __future__ import annotations

import importlib.util
import json
import stat
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest
from steady_actor.main import build_parser as actor_parser
from steady_actor.main import registration_argv
from steady_actor.register import RegistrationError, assignment_args

from .conftest import ADMIN_TOKEN, ApiServer, start_api

ROOT = Path(__file__).resolve().parents[2]
ROUTER = "tcp/router:7447"


def _compose_setup() -> ModuleType:
    spec = importlib.util.spec_from_file_location("compose_setup", ROOT / "deploy" / "compose_setup.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["compose_setup"] = module
    spec.loader.exec_module(module)
    return module


compose_setup = _compose_setup()


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiServer]:
    """An api configured as compose.yaml configures it (external learner and robots on the router)."""
    server = start_api(
        tmp_path_factory.mktemp("compose-api"),
        env={
            "STEADY_EXTERNAL_LEARNER_CONNECT": f'["{ROUTER}"]',
            "STEADY_ACTOR_ZENOH_MODE": "client",
            "STEADY_ACTOR_ZENOH_LISTEN": "[]",
        },
    )
    try:
        yield server
    finally:
        server.stop()


def _spec(run_id: str) -> dict[str, object]:
    spec = compose_setup.load_spec(ROOT / "configs" / "compose-test-run.json")
    return {**spec, "run_id": run_id}


def _setup(api: ApiServer, folder: Path, run_id: str) -> str:
    client = compose_setup.Api(api.url, ADMIN_TOKEN)
    client.wait_ready(10)
    return str(compose_setup.setup(client, _spec(run_id), folder, str(api.runs_dir), ROUTER))


def test_setup_creates_and_starts_the_run_and_robots_join_it(api: ApiServer, tmp_path: Path) -> None:
    assert _setup(api, tmp_path, "compose-a") == "running"
    token = (tmp_path / "robot.token").read_text()
    assert stat.S_IMODE((tmp_path / "robot.token").stat().st_mode) == 0o600
    assert (tmp_path / "run_id").read_text() == "compose-a"
    command = json.loads((tmp_path / "learner.json").read_text())
    assert command[command.index("--run-id") + 1] == "compose-a"
    assert command[command.index("--run-dir") + 1] == f"{api.runs_dir}/compose-a"
    with api.client() as admin:
        run = admin.get("/api/v1/runs/compose-a").json()
    assert run["state"] == "running" and run["spec"]["run_id"] == "compose-a"

    seen = []
    for name in ("robot-a1", "robot-a2"):
        args = actor_parser().parse_args(assignment_args(api.url, token, "compose-a", actor_id=name))
        assert args.zenoh_mode == "client" and args.zenoh_connect == [ROUTER]
        seen.append((args.actor_id, args.noise_seed))
    again = actor_parser().parse_args(assignment_args(api.url, token, "compose-a", actor_id="robot-a1"))
    assert (again.actor_id, again.noise_seed) == seen[0]  # a restarted robot gets its own slot back
    assert len({seed for _, seed in seen}) == 2


def test_a_second_up_reuses_the_token_and_leaves_the_run_running(api: ApiServer, tmp_path: Path) -> None:
    assert _setup(api, tmp_path, "compose-b") == "running"
    token = (tmp_path / "robot.token").read_text()
    with api.client() as admin:
        users = len(admin.get("/api/v1/users").json())
    assert _setup(api, tmp_path, "compose-b") == "running"
    assert (tmp_path / "robot.token").read_text() == token
    with api.client() as admin:
        assert len(admin.get("/api/v1/users").json()) == users


def test_the_secured_setup_names_the_robots_pool(
    api: ApiServer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """compose.secure.yaml's STEADY_ROBOT_POOL: the robots' token registers only as the users
    steady-certs issued (worker-0 .. worker-{N-1}); a second `up` with another pool makes a new token."""
    monkeypatch.setenv("STEADY_ROBOT_POOL", "worker-")
    monkeypatch.setenv("STEADY_ROBOTS", "2")
    assert _setup(api, tmp_path, "compose-pool") == "running"
    token = (tmp_path / "robot.token").read_text()
    first = actor_parser().parse_args(assignment_args(api.url, token, "compose-pool"))
    assert first.actor_id == "worker-0"
    with api.client(token) as robot:
        assert robot.get("/api/v1/me").json()["actor_pool"] == ["worker-0", "worker-1"]
        second = robot.post("/api/v1/runs/compose-pool/workers/register", json={}).json()
        assert second["actor_id"] == "worker-1"  # worker-0 was taken just above
        outside = robot.post("/api/v1/runs/compose-pool/workers/register", json={"actor_id": "worker-2"})
        assert outside.status_code == 403
    monkeypatch.setenv("STEADY_ROBOTS", "3")
    assert _setup(api, tmp_path, "compose-pool") == "running"
    assert (tmp_path / "robot.token").read_text() != token
    monkeypatch.setenv("STEADY_ROBOTS", "0")
    with pytest.raises(compose_setup.SetupError, match=r"STEADY_ROBOTS must be 1\.\.256"):
        _setup(api, tmp_path, "compose-pool")


def test_a_run_that_is_over_is_an_error_naming_the_way_out(api: ApiServer, tmp_path: Path) -> None:
    assert _setup(api, tmp_path, "compose-c") == "running"
    token = (tmp_path / "robot.token").read_text()
    with api.client() as admin:
        assert admin.post("/api/v1/runs/compose-c/stop").status_code == 200
    with pytest.raises(compose_setup.SetupError, match=r"docker compose down -v"):
        _setup(api, tmp_path, "compose-c")
    # a robot of that run is refused for good: exit 2 (compose_robot.sh: do not restart)
    argv = ["--api-url", api.url, "--run-id", "compose-c", "--actor-id", "robot-c1"]
    with pytest.raises(SystemExit) as ended:
        registration_argv([*argv, "--token", token])
    assert ended.value.code == 2


def test_registration_exits_2_when_refused_for_good_and_1_when_worth_a_retry(api: ApiServer) -> None:
    argv = ["--run-id", "nope", "--actor-id", "robot-x", "--token", "not-a-token"]
    with pytest.raises(SystemExit) as refused:
        registration_argv(["--api-url", api.url, *argv])
    assert refused.value.code == 2  # 401: a bad token stays bad
    with pytest.raises(SystemExit) as unreachable:
        registration_argv(["--api-url", "http://127.0.0.1:9", *argv])
    assert isinstance(unreachable.value.code, str) and "cannot reach" in unreachable.value.code  # exit 1


def test_which_api_answers_are_worth_a_retry() -> None:
    from steady_actor.register import _worth_retrying

    assert _worth_retrying(409, "worker registration raced; try again")
    assert _worth_retrying(503, "") and _worth_retrying(429, "") and _worth_retrying(408, "")
    for status, detail in [(401, ""), (403, ""), (404, ""), (422, ""), (409, "all 8 worker slot(s)")]:
        assert not _worth_retrying(status, detail), status
    assert not RegistrationError("x").retry


def test_setup_refuses_a_spec_without_run_id(tmp_path: Path) -> None:
    spec = json.loads((ROOT / "configs" / "compose-test-run.json").read_text())
    del spec["run_id"]
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(spec))
    with pytest.raises(compose_setup.SetupError, match="must set run_id"):
        compose_setup.load_spec(path)
    path.write_text(json.dumps({**spec, "run_id": "x", "workers": 0}))
    with pytest.raises(compose_setup.SetupError, match="workers"):
        compose_setup.load_spec(path)
