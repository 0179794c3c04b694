"""A real api server for the tests: `python -m steady_api serve` on a free loopback port, a real
database (a SQLite file in a temporary folder, or a fresh database on a throwaway PostgreSQL server,
see `postgres.py`), a real Zenoh session (loopback, no multicast). httpx talks to it.

The database backend is a fixture parameter: `shared_api` and `database_url` run each test that uses
them once on SQLite and once on PostgreSQL (ids `[sqlite]` / `[postgresql]`); `start_api` and the
module-scoped `api` take SQLite unless given a `database_url`."""

from __future__ import annotations

import os
import signal
import ssl
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import create_engine, text
from steady_shared.ports import free_port

from tests.waiting import wait_until

from .postgres import PostgresCluster, remove_cluster, start_cluster, unavailable_reason

ADMIN_TOKEN = "test-admin-token"
BACKENDS = ("sqlite", "postgresql")
"""The database backends the api is tested on (fixture parameters)."""

TINY_HYPERPARAMS: dict[str, Any] = {
    "policy_kwargs": {"net_arch": [16, 16]},
    "buffer_size": 5000,
    "batch_size": 32,
    "learning_starts": 100,
}


@dataclass
class ApiServer:
    """One api process and what it needs; `restart()` keeps the database, ports and runs folder."""

    root: Path
    executor: str = "external"
    database_url: str = ""
    """SQLAlchemy URL of the api's database; empty: a SQLite file in `root`."""
    env: dict[str, str] = field(default_factory=dict)
    port: int = field(default_factory=free_port)
    zenoh_port: int = field(default_factory=free_port)
    process: subprocess.Popen[bytes] | None = None
    starts: int = 0
    ca_file: Path | None = None
    """Set when the api serves HTTPS (STEADY_TLS_CERT in env): clients verify it against this CA."""

    @property
    def url(self) -> str:
        return f"{'http' if self.ca_file is None else 'https'}://127.0.0.1:{self.port}"

    @property
    def verify(self) -> Any:
        """httpx's `verify` for this api: its CA when it serves HTTPS."""
        return True if self.ca_file is None else ssl.create_default_context(cafile=str(self.ca_file))

    @property
    def zenoh_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.zenoh_port}"

    @property
    def db_path(self) -> Path:
        """The SQLite file (when `backend` is sqlite)."""
        return self.root / "api.db"

    @property
    def url_of_database(self) -> str:
        return self.database_url or f"sqlite:///{self.db_path}"

    @property
    def backend(self) -> str:
        return "postgresql" if self.url_of_database.startswith("postgresql") else "sqlite"

    def sql(self, statement: str, **params: Any) -> list[tuple[Any, ...]]:
        """Run one SQL statement on the api's database beside the api (any backend) and commit;
        returns its rows (none for a statement that returns none)."""
        engine = create_engine(self.url_of_database)
        try:
            with engine.begin() as connection:
                result = connection.execute(text(statement), params)
                return [tuple(row) for row in result] if result.returns_rows else []
        finally:
            engine.dispose()

    @property
    def runs_dir(self) -> Path:
        return self.root / "runs"

    @property
    def log_path(self) -> Path:
        return self.root / f"api-{self.starts}.log"

    def environment(self) -> dict[str, str]:
        return {
            **os.environ,
            "PYTHONUNBUFFERED": "1",
            "STEADY_DATABASE_URL": self.url_of_database,
            "STEADY_ADMIN_TOKEN": ADMIN_TOKEN,
            "STEADY_HOST": "127.0.0.1",
            "STEADY_PORT": str(self.port),
            "STEADY_ZENOH_LISTEN": f'["{self.zenoh_endpoint}"]',
            "STEADY_RUNS_DIR": str(self.runs_dir),
            "STEADY_EXECUTOR": self.executor,
            "STEADY_LEARNER_TORCH_THREADS": "1",
            "STEADY_SUPERVISE_EVERY_S": "0.2",
            "STEADY_STOP_DRAIN_S": "3",
            "STEADY_LOG_LEVEL": "info",
            **self.env,
        }

    def start(self, timeout_s: float = 30.0) -> None:
        self.starts += 1
        log_file = open(self.log_path, "wb")  # noqa: SIM115 - the child owns it
        self.process = subprocess.Popen(
            [sys.executable, "-m", "steady_api", "serve"],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=self.environment(),
            start_new_session=True,
        )
        log_file.close()

        def ready() -> bool:
            assert self.process is not None
            if self.process.poll() is not None:
                raise AssertionError(f"the api exited with {self.process.returncode}:\n{self.log()}")
            try:
                return httpx.get(f"{self.url}/readyz", timeout=1.0, verify=self.verify).status_code == 200
            except httpx.HTTPError:
                return False

        wait_until(ready, timeout_s, "the api to be ready", every_s=0.1)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-4000:]

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.process = None

    def kill(self) -> None:
        """SIGKILL: the api dies without any cleanup."""
        if self.process is not None:
            self.process.kill()
            self.process.wait()
        self.process = None

    def kill_learners(self) -> None:
        """Learners outlive the api by design; a test run must not leave any behind."""
        if self.backend == "sqlite" and not self.db_path.exists():
            return
        rows = self.sql("SELECT id, learner_pid FROM runs WHERE learner_pid IS NOT NULL")
        for run_id, pid in rows:
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"steady_learner" in cmdline and run_id.encode() in cmdline:
                os.kill(pid, signal.SIGKILL)

    def restart(self) -> None:
        self.stop()
        self.start()

    def client(self, token: str | None = ADMIN_TOKEN, **kwargs: Any) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token is not None else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=30.0, verify=self.verify, **kwargs)


def start_api(root: Path, **kwargs: Any) -> ApiServer:
    root.mkdir(parents=True, exist_ok=True)
    server = ApiServer(root=root, **kwargs)
    server.start()
    return server


@pytest.fixture(scope="session")
def postgres_cluster() -> Iterator[PostgresCluster]:
    """One throwaway PostgreSQL server for the whole session (skipped where none can be started)."""
    reason = unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    cluster = start_cluster(free_port)
    try:
        yield cluster
    finally:
        remove_cluster(cluster)


def new_database(backend: str, request: pytest.FixtureRequest, folder: Path) -> str:
    """The URL of a new, empty database on `backend` (a SQLite file in `folder`)."""
    if backend == "postgresql":
        cluster: PostgresCluster = request.getfixturevalue("postgres_cluster")
        return cluster.create_database()
    folder.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{folder / 'test.db'}"


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A new, empty database for one test, once per backend (nothing migrated yet)."""
    return new_database(request.param, request, tmp_path / "db")


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiServer]:
    """An api with the external executor (no learner processes), shared by a module's tests."""
    server = start_api(tmp_path_factory.mktemp("api"))
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="session", params=BACKENDS)
def shared_api(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[ApiServer]:
    """One external-executor api per database backend for every module that does not need a fresh
    database (a module opts in by defining `api` from it), which saves a server start per module;
    each of those modules runs once per backend."""
    root = tmp_path_factory.mktemp(f"shared-api-{request.param}")
    database_url = "" if request.param == "sqlite" else new_database(request.param, request, root)
    server = start_api(root, database_url=database_url)
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def admin(api: ApiServer) -> Iterator[httpx.Client]:
    with api.client() as client:
        yield client


def make_run(client: httpx.Client, **spec: Any) -> dict[str, Any]:
    body = {"name": "test-run", "env": "Pendulum-v1", "hyperparams": dict(TINY_HYPERPARAMS), **spec}
    response = client.post("/api/v1/runs", json=body)
    assert response.status_code == 201, response.text
    result: dict[str, Any] = response.json()
    return result


def make_token(
    client: httpx.Client, role: str, run_id: str | None = None, name: str = "t", **fields: Any
) -> str:
    """A new user's token; `fields` are further UserCreate fields (actor_id, actor_pool)."""
    response = client.post("/api/v1/users", json={"name": name, "role": role, "run_id": run_id, **fields})
    assert response.status_code == 201, response.text
    token: str = response.json()["token"]
    return token


class ZenohPeer:
    """A Zenoh session in the test process, connected to the api's endpoint: it plays the learner and
    the actors of a run (the real ones run in the end-to-end test) and listens to the api's commands."""

    def __init__(self, api: ApiServer, run_id: str) -> None:
        import zenoh
        from steady_shared.protocol.keys import Keys
        from steady_shared.zenoh.session import ZenohSettings, open_session

        self.run_id = run_id
        self.keys = Keys(run_id)
        self.session = open_session(ZenohSettings(connect=(api.zenoh_endpoint,), listen=("tcp/127.0.0.1:0",)))
        self.commands: list[tuple[float, Any]] = []
        self._zenoh = zenoh
        self._subscriber = self.session.declare_subscriber(self.keys.commands(), self._on_command)
        self._tokens: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self._status_seq = 0

    def _on_command(self, sample: Any) -> None:
        from steady_shared.protocol.codec import decode
        from steady_shared.protocol.messages import Command

        self.commands.append((time.monotonic(), decode(sample.payload.to_bytes(), expect=Command)))

    def put(self, key: str, message: Any) -> None:
        from steady_shared.protocol.codec import encode

        self.session.put(key, encode(message), congestion_control=self._zenoh.CongestionControl.BLOCK)

    def episode(self, actor_id: str, **fields: Any) -> None:
        from steady_shared.protocol.messages import EpisodeReport

        seq = self._seq.get(actor_id, 0)
        self._seq[actor_id] = seq + 1
        values: dict[str, Any] = {
            "run_id": self.run_id,
            "actor_id": actor_id,
            "seq": seq,
            "policy_version": 0,
            "episode": seq,
            "steps_total": 200 * (seq + 1),
            "length": 200,
            "episode_return": -1000.0 + seq,
            "continuity_cost": 0.5,
            "deterministic": False,
            "achieved_hz": 50.0,
            "jitter_p99_ms": 0.2,
            "dropped_batches": 0,
            **fields,
        }
        self.put(self.keys.episodes(actor_id), EpisodeReport(**values))

    def status(self, num_timesteps: int, **fields: Any) -> None:
        from steady_shared.protocol.messages import LearnerStatus

        values: dict[str, Any] = {
            "run_id": self.run_id,
            "seq": self._status_seq,
            "num_timesteps": num_timesteps,
            "total_timesteps": 20_000,
            "n_updates": max(0, num_timesteps - 100),
            "weights_version": 0,
            "episodes": 1,
            "counters": {"transport/lost": 0, "transport/transitions": num_timesteps},
            "metrics": {"train/actor_loss": 1.5, "train/ent_coef": 0.1, "train/critic_loss": float("nan")},
            **fields,
        }
        self._status_seq += 1
        self.put(self.keys.learner_status(), LearnerStatus(**values))

    def weights(
        self, version: int, log_std: Any, *, obs_dim: int = 3, net_arch: tuple[int, ...] = (16, 16)
    ) -> None:
        import numpy as np
        from steady_shared.policies.sac_actor import PolicyConfig
        from steady_shared.protocol.messages import PolicyWeights

        rng = np.random.default_rng(version)
        arrays: dict[str, Any] = {}
        inputs = obs_dim
        for i, size in enumerate(net_arch):
            arrays[f"latent.{i}.weight"] = rng.standard_normal((size, inputs)).astype(np.float32)
            arrays[f"latent.{i}.bias"] = np.zeros(size, np.float32)
            inputs = size
        action_dim = log_std.shape[1]
        arrays["mu.weight"] = rng.standard_normal((action_dim, inputs)).astype(np.float32)
        arrays["mu.bias"] = np.zeros(action_dim, np.float32)
        arrays["log_std"] = np.asarray(log_std, np.float32)
        config = PolicyConfig(
            activation="relu", clip_mean=2.0, use_expln=False, full_std=True, net_arch=net_arch
        )
        message = PolicyWeights(
            run_id=self.run_id,
            version=version,
            num_timesteps=100 * version,
            n_updates=10 * version,
            arrays=arrays,
            config=config.to_dict(),
        )
        self.put(self.keys.weights(), message)

    def alive(self, actor_id: str, alive: bool = True) -> None:
        if alive:
            self._tokens[actor_id] = self.session.liveliness().declare_token(self.keys.actor_alive(actor_id))
        elif actor_id in self._tokens:
            self._tokens.pop(actor_id).undeclare()

    def learner_alive(self, alive: bool = True) -> None:
        self.alive("__learner__", False)
        if alive:
            self._tokens["__learner__"] = self.session.liveliness().declare_token(self.keys.learner_alive())

    def close(self) -> None:
        for token in self._tokens.values():
            token.undeclare()
        self._subscriber.undeclare()
        self.session.close()
