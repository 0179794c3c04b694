"""Compose's one-shot `setup` service: put the deployment's run in the api and hand out what the
learner and robots need to join it.

    python /app/deploy/compose_setup.py [SPEC_FILE]      # default $STEADY_RUN_SPEC

1. Reads the run spec (JSON, `configs/compose-run.json` by default) and validates it with the api's
   own `RunSpec`; the spec must name its `run_id` (the learner service and robots use it).
2. Creates the run over REST (admin token from STEADY_ADMIN_TOKEN), or finds it from an earlier `up`.
3. Keeps a robot token for the run in SETUP_DIR/robot.token (reused while the api still accepts it).
4. Writes SETUP_DIR/learner.json: the learner's command line, made by the api's `learner_argv` for
   this spec (so the learner trains exactly what the api stored), as a Zenoh client of the router.
5. Starts the run (created -> running). A run that is already active is left as it is; a run that is
   over (finished, failed) is an error: `docker compose down -v` starts afresh.

Environment: STEADY_ROBOT_POOL and STEADY_ROBOTS (the robot token's actor_pool: PREFIX0 ..
PREFIX{N-1}; compose.secure.yaml sets worker- and 8), STEADY_ADMIN_TOKEN, STEADY_API_URL
(http://api:8000; https is verified against STEADY_API_CA, the deployment's CA, in the secured
compose), STEADY_RUN_SPEC, STEADY_SETUP_DIR
(/app/setup), STEADY_RUNS_DIR (/app/runs), STEADY_ROUTER (tcp/router:7447), STEADY_API_WAIT_S (120).
Exit 0 when the run is active and the files are written; 1 with the reason otherwise.
"""

from __future__ import annotations

import json
import os
import ssl
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

ACTIVE = ("running", "paused")
OVER = ("stopping", "finished", "failed")


class SetupError(RuntimeError):
    """Setting the run up failed; the message says what to do."""


class Api:
    """The few REST calls setup makes (standard library only)."""

    def __init__(self, url: str, token: str, timeout_s: float = 30.0, ca_file: str | None = None) -> None:
        self.url = url.rstrip("/")
        self.token = token
        self.timeout_s = timeout_s
        self.context = ssl.create_default_context(cafile=ca_file) if url.startswith("https:") else None

    def call(self, method: str, path: str, body: Any = None, token: str | None = None) -> tuple[int, Any]:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(
            self.url + path,
            data=data,
            method=method,
            headers={"Authorization": f"Bearer {token or self.token}", "Content-Type": "application/json"},
        )
        try:
            with urllib.request.urlopen(request, timeout=self.timeout_s, context=self.context) as response:
                return response.status, json.loads(response.read() or b"null")
        except urllib.error.HTTPError as error:
            try:
                detail = json.loads(error.read() or b"null")
            except ValueError:
                detail = None
            return error.code, detail

    def wait_ready(self, wait_s: float) -> None:
        deadline = time.monotonic() + wait_s
        while True:
            try:
                with urllib.request.urlopen(
                    self.url + "/readyz", timeout=5, context=self.context
                ) as response:
                    if response.status == 200:
                        return
            except (urllib.error.URLError, OSError):
                pass
            if time.monotonic() >= deadline:
                raise SetupError(f"the api at {self.url} was not ready within {wait_s:.0f} s")
            time.sleep(1.0)


def load_spec(path: Path) -> dict[str, Any]:
    """The spec file as a dict, validated by the api's RunSpec; SetupError naming what is wrong."""
    from pydantic import ValidationError
    from steady_api.spec import RunSpec

    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise SetupError(f"cannot read the run spec {path}: {error}") from None
    try:
        spec = RunSpec.model_validate(raw)
    except ValidationError as error:
        raise SetupError(f"the run spec {path} is not valid:\n{error}") from None
    if spec.run_id is None:
        raise SetupError(f"the run spec {path} must set run_id (the learner and robots join that run)")
    return dict(raw)


def learner_command(spec: dict[str, Any], run_dir: str, router: str) -> list[str]:
    """steady-learner's arguments for this spec: the api's own learner_argv (what its local executor
    would run), connected to the router as a Zenoh client instead of listening on a port."""
    from steady_api.executor import learner_argv
    from steady_api.settings import ApiSettings
    from steady_api.spec import RunSpec

    run_spec = RunSpec.model_validate(spec)
    argv = learner_argv(str(run_spec.run_id), run_spec, Path(run_dir), "-", [router], ApiSettings())
    at = argv.index("--zenoh-listen")
    del argv[at : at + 2]
    return [*argv, "--zenoh-mode", "client"]


def ensure_run(api: Api, spec: dict[str, Any]) -> dict[str, Any]:
    run_id = spec["run_id"]
    status, body = api.call("POST", "/api/v1/runs", spec)
    if status == 201:
        print(f"compose_setup: created run {run_id}")
        return dict(body)
    if status != 409:
        raise SetupError(f"the api refused the run ({status}): {body}")
    status, body = api.call("GET", f"/api/v1/runs/{run_id}")
    if status != 200:
        raise SetupError(f"run {run_id} exists but cannot be read ({status}): {body}")
    print(f"compose_setup: run {run_id} exists (state {body['state']})")
    return dict(body)


def robot_pool() -> list[str] | None:
    """The actor ids the robots' token may register as: STEADY_ROBOT_POOL (a prefix) with
    STEADY_ROBOTS of them (compose.secure.yaml: worker-0 .. worker-7, the users steady-certs issued);
    None without STEADY_ROBOT_POOL (any free slot)."""
    prefix = os.environ.get("STEADY_ROBOT_POOL")
    if not prefix:
        return None
    count = int(os.environ.get("STEADY_ROBOTS", "8"))
    if not 1 <= count <= 256:
        raise SetupError(f"STEADY_ROBOTS must be 1..256, got {count}")
    return [f"{prefix}{n}" for n in range(count)]


def ensure_robot_token(api: Api, run_id: str, path: Path, pool: list[str] | None = None) -> None:
    if path.is_file():
        status, me = api.call("GET", "/api/v1/me", token=path.read_text().strip())
        if status == 200 and me.get("run_id") == run_id and me.get("actor_pool") == pool:
            return
    body: dict[str, Any] = {"name": "compose-robots", "role": "robot", "run_id": run_id}
    if pool is not None:
        body["actor_pool"] = pool
    status, body = api.call("POST", "/api/v1/users", body)
    if status != 201:
        raise SetupError(f"the api refused a robot token for run {run_id} ({status}): {body}")
    write_private(path, body["token"])
    print(f"compose_setup: a new robot token for run {run_id} is in {path}")


def write_private(path: Path, text: str) -> None:
    """Write a file only this user can read, atomically."""
    part = path.with_name(path.name + ".part")
    fd = os.open(part, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as file:
        file.write(text)
    part.replace(path)


def setup(api: Api, spec: dict[str, Any], setup_dir: Path, runs_dir: str, router: str) -> str:
    """Create (or find) and start the run; write the robot token, run id and learner command. Returns
    the run's state."""
    run_id = spec["run_id"]
    run = ensure_run(api, spec)
    if run["state"] in OVER:
        raise SetupError(
            f"run {run_id} is {run['state']}: `docker compose down -v` starts afresh, "
            "or give the spec another run_id"
        )
    setup_dir.mkdir(parents=True, exist_ok=True)
    ensure_robot_token(api, run_id, setup_dir / "robot.token", robot_pool())
    command = learner_command(spec, f"{runs_dir.rstrip('/')}/{run_id}", router)
    write_private(setup_dir / "learner.json", json.dumps(command))
    write_private(setup_dir / "run_id", run_id)
    if run["state"] == "created":
        status, body = api.call("POST", f"/api/v1/runs/{run_id}/start", {"reason": "compose up"})
        if status != 200:
            raise SetupError(f"the api did not start run {run_id} ({status}): {body}")
        print(f"compose_setup: started run {run_id}")
        return str(body["state"])
    return str(run["state"])


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    token = os.environ.get("STEADY_ADMIN_TOKEN", "")
    spec_path = Path(args[0] if args else os.environ.get("STEADY_RUN_SPEC", "/app/configs/compose-run.json"))
    try:
        if not token:
            raise SetupError("STEADY_ADMIN_TOKEN is not set")
        spec = load_spec(spec_path)
        api = Api(
            os.environ.get("STEADY_API_URL", "http://api:8000"),
            token,
            ca_file=os.environ.get("STEADY_API_CA") or None,
        )
        api.wait_ready(float(os.environ.get("STEADY_API_WAIT_S", "120")))
        state = setup(
            api,
            spec,
            Path(os.environ.get("STEADY_SETUP_DIR", "/app/setup")),
            os.environ.get("STEADY_RUNS_DIR", "/app/runs"),
            os.environ.get("STEADY_ROUTER", "tcp/router:7447"),
        )
    except (SetupError, OSError, ValueError, KeyError) as error:
        print(f"compose_setup: {error}", file=sys.stderr)
        return 1
    print(f"compose_setup: run {spec['run_id']} is {state}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
