"""A real api for the CLI tests: `python -m steady_api serve` (uvicorn) on a free loopback port, a real
SQLite file in a temporary folder, the bootstrap admin token from STEADY_ADMIN_TOKEN, its Zenoh bridge on
another free loopback port. Learners are external (`STEADY_EXECUTOR=external`): starting a run changes
its state and commands the data plane, but starts no training process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from steady_shared.ports import free_port

ADMIN_TOKEN = "cli-test-admin-token-0123456789"


@dataclass
class ApiServer:
    url: str
    token: str
    zenoh_endpoint: str
    runs_dir: Path
    log_path: Path

    def client(self, token: str | None = None) -> httpx.Client:
        return httpx.Client(
            base_url=self.url, headers={"Authorization": f"Bearer {token or self.token}"}, timeout=10.0
        )

    def create_run(self, **spec: Any) -> dict[str, Any]:
        body = {"name": "cli-test", "env": "Pendulum-v1", **spec}
        with self.client() as http:
            response = http.post("/api/v1/runs", json=body)
        assert response.status_code == 201, response.text
        return dict(response.json())

    def state(self, run_id: str) -> str:
        with self.client() as http:
            return str(http.get(f"/api/v1/runs/{run_id}").json()["state"])


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiServer]:
    root = tmp_path_factory.mktemp("api")
    port, zenoh_port = free_port(), free_port()
    zenoh_endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    env = {
        **os.environ,
        "STEADY_DATABASE_URL": f"sqlite:///{root / 'api.db'}",
        "STEADY_ADMIN_TOKEN": ADMIN_TOKEN,
        "STEADY_RUNS_DIR": str(root / "runs"),
        "STEADY_EXECUTOR": "external",
        "STEADY_ZENOH_LISTEN": json.dumps([zenoh_endpoint]),
        "STEADY_LOG_LEVEL": "warning",
    }
    env.pop("STEADY_TOKEN", None)
    env.pop("STEADY_API_URL", None)
    log_path = root / "api.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            [sys.executable, "-m", "steady_api", "serve", "--host", "127.0.0.1", "--port", str(port)],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=root,
            start_new_session=True,
        )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            if process.poll() is not None:
                pytest.fail(f"the api exited with {process.returncode}:\n{log_path.read_text()[-3000:]}")
            try:
                if httpx.get(f"{url}/readyz", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"the api was not ready within 60 s:\n{log_path.read_text()[-3000:]}")
            time.sleep(0.1)
        yield ApiServer(url, ADMIN_TOKEN, zenoh_endpoint, root / "runs", log_path)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
