"""The api's settings: one pydantic-settings class, read from `STEADY_*` environment variables.

Built once by the `steady-api` command (or by a test) and passed to `create_app`; nothing reads the
environment at import time. List values are written as JSON in the environment, for example
`STEADY_ZENOH_LISTEN='["tcp/127.0.0.1:7450"]'`.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict
from steady_shared.zenoh.session import loopback_host


class ApiSettings(BaseSettings):
    """Everything the api process needs; every field can be set as `STEADY_<FIELD NAME>`."""

    model_config = SettingsConfigDict(env_prefix="STEADY_", extra="ignore", frozen=True)

    database_url: str = "sqlite:///steady-api.db"
    """SQLAlchemy URL: a SQLite file by default, or postgresql+psycopg://user:pass@host/db."""
    admin_token: SecretStr | None = None
    """A bootstrap admin token (`STEADY_ADMIN_TOKEN`); never stored. Or run `steady-api create-admin`."""
    host: str = "127.0.0.1"
    """Address uvicorn binds to."""
    port: int = Field(default=8000, ge=0, le=65535)
    """Port uvicorn binds to."""
    tls_cert: Path | None = None
    """HTTPS: the server certificate (PEM; `steady-certs`' api/https-cert.pem). Needs tls_key."""
    tls_key: Path | None = None
    """HTTPS: the certificate's private key (PEM; api/https-key.pem)."""
    migrate_on_start: bool = True
    """Run `alembic upgrade head` when the app starts (else run `steady-api migrate` first)."""
    runs_dir: Path = Path("runs")
    """Each run's learner writes runs_dir/RUN_ID (checkpoints, logs, summary)."""
    demos_dir: Path = Path("demos")
    """The demonstrations a run spec may name (`demos`): Minari datasets, each a folder here
    (`steady-actor --record` writes them; copy or link Minari's own from ~/.minari/datasets)."""
    max_body_bytes: int = Field(default=1024 * 1024, ge=1024)
    """Request bodies larger than this are refused with 413."""

    executor: Literal["local", "external"] = "local"
    """local: the api starts each run's learner as its own process (`python -m steady_learner.main`);
    external: learners are started by someone else (a compose service) and only commanded over Zenoh."""
    learner_python: str = sys.executable
    """Interpreter that runs local learners."""
    learner_host: str = "127.0.0.1"
    """Local learners listen for actors on tcp/LEARNER_HOST:<free port>."""
    learner_torch_threads: int = Field(default=1, ge=0)
    """torch intra-op threads of a local learner (0: torch's default)."""
    learner_extra_args: list[str] = Field(default_factory=list)
    """Extra steady-learner flags for every local learner (e.g. ["--publish-every-s", "1"])."""
    external_learner_connect: list[str] = Field(default_factory=list)
    """external executor: the endpoints actors connect to (e.g. ["tcp/router:7447"])."""
    stop_drain_s: float = Field(default=5.0, ge=0)
    """On stop, wait this long at most for the actors to leave before interrupting the learner."""
    supervise_every_s: float = Field(default=0.5, gt=0)
    """How often learner processes are checked."""

    zenoh_enabled: bool = True
    """Open the Zenoh bridge (off only for tests of the REST layer alone)."""
    zenoh_mode: Literal["peer", "client", "router"] = "peer"
    zenoh_listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7450"])
    """Endpoints the api's Zenoh session listens on; local learners connect to the first one."""
    zenoh_connect: list[str] = Field(default_factory=list)
    """Endpoints the api's Zenoh session connects to (a router in compose)."""
    zenoh_config: str | None = None
    """A json5 Zenoh config file (TLS, access control); the fields above override it."""
    zenoh_security: str | None = None
    """Zenoh security folder (`STEADY_ZENOH_SECURITY`, from steady-certs: ca.pem, credentials.txt,
    robots.txt): TLS and login for the api's session (client mode), and the robots' credentials
    that registration hands out."""
    actor_zenoh_listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    """What an Assignment tells actors to listen on (peer mode on loopback by default)."""
    actor_zenoh_mode: Literal["peer", "client"] = "peer"
    """What an Assignment tells actors their Zenoh mode is."""

    recorder_queue_size: int = Field(default=20_000, ge=10)
    """Messages from Zenoh waiting to be written; beyond it they are dropped and counted."""
    events_buffer: int = Field(default=1000, ge=10)
    """Server-sent events kept for clients that reconnect with Last-Event-ID."""
    max_event_streams: int = Field(default=64, ge=1)
    """Open event streams the api serves at once; one more is answered 503 with Retry-After."""
    max_event_streams_per_token: int = Field(default=8, ge=1)
    """Open event streams one token may hold; one more is answered 429 with Retry-After."""
    allowed_env_factories: list[str] = Field(default_factory=list)
    """`module:factory` envs a run may name (422 otherwise). Registered gymnasium ids are always
    allowed. Advisory: each robot checks its own allow-list (`steady-actor --allow-env`)."""
    allowed_env_imports: list[str] = Field(default_factory=list)
    """Modules a run's `env_imports` may name (422 otherwise); the robot checks its own list too."""
    allowed_wrappers: list[str] = Field(default_factory=list)
    """`module:Class` wrappers a run may name (Steady's named wrappers are always allowed)."""
    log_level: str = "info"

    @field_validator("zenoh_listen", "zenoh_connect", "external_learner_connect", "actor_zenoh_listen")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for endpoint in value:
            if "/" not in endpoint:
                raise ValueError(f"zenoh endpoint {endpoint!r} must look like tcp/HOST:PORT")
        return value

    @model_validator(mode="after")
    def _security_needs_external_learners(self) -> ApiSettings:
        if self.zenoh_security is not None and self.executor == "local":
            raise ValueError(
                "STEADY_ZENOH_SECURITY needs STEADY_EXECUTOR=external: with security every process is a "
                "client of a steady-router, and local learners are peers of the api"
            )
        return self

    @model_validator(mode="after")
    def _tls_pair(self) -> ApiSettings:
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ValueError("STEADY_TLS_CERT and STEADY_TLS_KEY go together: set both for HTTPS, or neither")
        for name, path in (("STEADY_TLS_CERT", self.tls_cert), ("STEADY_TLS_KEY", self.tls_key)):
            if path is not None and not path.is_file():
                raise ValueError(f"{name} {path} is not a readable file")
        return self

    @model_validator(mode="after")
    def _robot_passwords_need_https(self) -> ApiSettings:
        if self.zenoh_security is not None and self.tls_cert is None and not loopback_host(self.host):
            raise ValueError(
                f"STEADY_ZENOH_SECURITY hands each robot its Zenoh password at registration: serving it "
                f"over plain HTTP on {self.host} would send the passwords in clear. Set STEADY_TLS_CERT and "
                "STEADY_TLS_KEY (steady-certs writes api/https-cert.pem and https-key.pem) or bind 127.0.0.1"
            )
        return self

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")
