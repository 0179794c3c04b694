"""Database tables (SQLAlchemy 2 ORM). The schema itself is created by the Alembic migrations in
`steady_api/migrations`; a test checks that these models and the migrated schema agree."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeEngine


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A timezone-aware UTC datetime on every backend (SQLite keeps no zone: it is re-attached)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime given to a UTC column")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def widened(wide: TypeEngine[Any], as_created: TypeEngine[Any]) -> TypeEngine[Any]:
    """A column type widened by migration 0003 (`wide`) on every backend but SQLite, which keeps the
    type 0001 created (`as_created`): SQLite's INTEGER already holds 64-bit values and it enforces no
    VARCHAR length, so its tables are not rebuilt."""
    return wide.with_variant(as_created, "sqlite")


INT64 = widened(BigInteger(), Integer())
"""A protocol count or version (up to 2**63 - 1) in a column 0001 created as INTEGER."""


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {datetime: UTCDateTime, dict[str, Any]: JSON}


class User(Base):
    """A token holder. Only the SHA-256 of the token is stored."""

    __tablename__ = "users"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    role: Mapped[str] = mapped_column(String(16))
    run_id: Mapped[str | None] = mapped_column(String(64), ForeignKey("runs.id", ondelete="CASCADE"))
    actor_id: Mapped[str | None] = mapped_column(String(64))
    """A robot token's one actor id (None: see actor_pool)."""
    actor_pool: Mapped[list[str] | None] = mapped_column(JSON)
    """The actor ids a robot token may register as, one at a time (None with actor_id None: any free
    slot of its run; refused with Zenoh security, where each id is a deployment-wide login)."""
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Run(Base):
    """One training run: its validated spec, its lifecycle state and the latest learner progress."""

    __tablename__ = "runs"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    env: Mapped[str] = mapped_column(String(200), index=True)
    state: Mapped[str] = mapped_column(String(16), index=True)
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column()
    finished_at: Mapped[datetime | None] = mapped_column()
    state_changed_at: Mapped[datetime] = mapped_column(default=utcnow)
    stop_reason: Mapped[str | None] = mapped_column(widened(String(1000), String(200)))
    error: Mapped[str | None] = mapped_column(Text)
    estopped: Mapped[bool] = mapped_column(Boolean, default=False)
    run_dir: Mapped[str] = mapped_column(String(1000))
    learner_endpoint: Mapped[str | None] = mapped_column(String(200))
    learner_pid: Mapped[int | None] = mapped_column(Integer)
    learner_online: Mapped[bool] = mapped_column(Boolean, default=False)
    total_timesteps: Mapped[int] = mapped_column(BigInteger)
    num_timesteps: Mapped[int] = mapped_column(BigInteger, default=0)
    n_updates: Mapped[int] = mapped_column(BigInteger, default=0)
    episodes: Mapped[int] = mapped_column(INT64, default=0)
    weights_version: Mapped[int] = mapped_column(INT64, default=-1)
    last_status_at: Mapped[datetime | None] = mapped_column()
    counters: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    status_metrics: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class Worker(Base):
    """One worker slot of a run: the actor holding it, its noise stream and its latest progress.
    `role` is "train" (slots 0..workers-1, one noise stream each) or "eval" (an evaluation actor,
    numbered after the training slots, with no noise stream and no steps in the run's step count)."""

    __tablename__ = "workers"
    __table_args__ = (
        UniqueConstraint("run_id", "slot", name="uq_workers_run_slot"),
        UniqueConstraint("run_id", "actor_id", name="uq_workers_run_actor"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[str] = mapped_column(String(64), ForeignKey("runs.id", ondelete="CASCADE"))
    slot: Mapped[int] = mapped_column(Integer)
    actor_id: Mapped[str] = mapped_column(String(64))
    user_id: Mapped[int | None] = mapped_column(Integer, ForeignKey("users.id", ondelete="SET NULL"))
    """The robot token that registered this actor id (None: an operator, or before migration 0005):
    only it may register as this actor again and get its Zenoh login."""
    role: Mapped[str] = mapped_column(String(8), default="train", server_default="train")
    noise_seed: Mapped[int] = mapped_column(BigInteger)
    noise_resamples: Mapped[int] = mapped_column(BigInteger, default=0)
    reseeds: Mapped[int] = mapped_column(Integer, default=0)
    registered: Mapped[bool] = mapped_column(Boolean, default=True)
    registered_at: Mapped[datetime] = mapped_column(default=utcnow)
    online: Mapped[bool] = mapped_column(Boolean, default=False)
    last_seen: Mapped[datetime | None] = mapped_column()
    steps: Mapped[int] = mapped_column(BigInteger, default=0)
    episodes: Mapped[int] = mapped_column(Integer, default=0)
    continuity_cost: Mapped[float | None] = mapped_column(Float)
    last_return: Mapped[float | None] = mapped_column(Float)
    refusal: Mapped[str | None] = mapped_column(Text)
    """Why the robot refused its assignment (its report), until it registers again."""
    refused_at: Mapped[datetime | None] = mapped_column()


class Episode(Base):
    """One EpisodeReport as it arrived over Zenoh; `run_step` is the run's step count when it arrived
    (the sum of every worker's latest `steps_total`), the x axis of the learning curves."""

    __tablename__ = "episodes"
    __table_args__ = (
        Index("ix_episodes_run_det_step", "run_id", "deterministic", "run_step"),
        Index("ix_episodes_run_actor_seq", "run_id", "actor_id", "seq"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[str] = mapped_column(String(64), ForeignKey("runs.id", ondelete="CASCADE"))
    actor_id: Mapped[str] = mapped_column(String(64))
    seq: Mapped[int] = mapped_column(BigInteger)
    episode: Mapped[int] = mapped_column(BigInteger)
    policy_version: Mapped[int] = mapped_column(INT64)
    steps_total: Mapped[int] = mapped_column(BigInteger)
    run_step: Mapped[int] = mapped_column(BigInteger)
    length: Mapped[int] = mapped_column(INT64)
    episode_return: Mapped[float] = mapped_column(Float)
    continuity_cost: Mapped[float] = mapped_column(Float)
    deterministic: Mapped[bool] = mapped_column(Boolean)
    achieved_hz: Mapped[float] = mapped_column(Float)
    jitter_p99_ms: Mapped[float] = mapped_column(Float)
    dropped_batches: Mapped[int] = mapped_column(BigInteger)
    mean_abs_action_diff: Mapped[float | None] = mapped_column(Float)
    reward_primary: Mapped[float | None] = mapped_column(Float)
    reward_penalty: Mapped[float | None] = mapped_column(Float)
    noise_seed: Mapped[int | None] = mapped_column(BigInteger)
    noise_resamples: Mapped[int | None] = mapped_column(BigInteger)
    weights_timesteps: Mapped[int | None] = mapped_column(BigInteger)
    eval_at_step: Mapped[int | None] = mapped_column(BigInteger)
    cut: Mapped[bool | None] = mapped_column(Boolean)
    """The env did not end the episode (a stop, pause, estop...): kept out of the curves and evaluations."""
    intervened_steps: Mapped[int | None] = mapped_column(BigInteger)
    """Steps an intervention source commanded (null: a report older than protocol version 7)."""
    received_at: Mapped[datetime] = mapped_column(default=utcnow)


class MetricPoint(Base):
    """One value of a learner time series (from LearnerStatus or published weights) at a run step."""

    __tablename__ = "metric_points"
    __table_args__ = (Index("ix_metric_points_run_name_step", "run_id", "name", "step"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[str] = mapped_column(String(64), ForeignKey("runs.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(256))
    step: Mapped[int] = mapped_column(BigInteger)
    value: Mapped[float] = mapped_column(Float)
    recorded_at: Mapped[datetime] = mapped_column(default=utcnow)
