"""Initial schema: users, runs, workers, episodes, metric points.

Revision ID: 0001
Revises:
Create Date: 2025-01-01
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from steady_api.models import UTCDateTime

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "runs",
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("env", sa.String(200), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("created_at", UTCDateTime(), nullable=False),
        sa.Column("started_at", UTCDateTime(), nullable=True),
        sa.Column("finished_at", UTCDateTime(), nullable=True),
        sa.Column("state_changed_at", UTCDateTime(), nullable=False),
        sa.Column("stop_reason", sa.String(200), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("estopped", sa.Boolean(), nullable=False),
        sa.Column("run_dir", sa.String(1000), nullable=False),
        sa.Column("learner_endpoint", sa.String(200), nullable=True),
        sa.Column("learner_pid", sa.Integer(), nullable=True),
        sa.Column("learner_online", sa.Boolean(), nullable=False),
        sa.Column("total_timesteps", sa.BigInteger(), nullable=False),
        sa.Column("num_timesteps", sa.BigInteger(), nullable=False),
        sa.Column("n_updates", sa.BigInteger(), nullable=False),
        sa.Column("episodes", sa.Integer(), nullable=False),
        sa.Column("weights_version", sa.Integer(), nullable=False),
        sa.Column("last_status_at", UTCDateTime(), nullable=True),
        sa.Column("counters", sa.JSON(), nullable=False),
        sa.Column("status_metrics", sa.JSON(), nullable=False),
    )
    op.create_index("ix_runs_env", "runs", ["env"])
    op.create_index("ix_runs_state", "runs", ["state"])
    op.create_table(
        "users",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("role", sa.String(16), nullable=False),
        sa.Column("run_id", sa.String(64), sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=True),
        sa.Column("token_hash", sa.String(64), nullable=False, unique=True),
        sa.Column("created_at", UTCDateTime(), nullable=False),
    )
    op.create_table(
        "workers",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("run_id", sa.String(64), sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False),
        sa.Column("slot", sa.Integer(), nullable=False),
        sa.Column("actor_id", sa.String(64), nullable=False),
        sa.Column("noise_seed", sa.BigInteger(), nullable=False),
        sa.Column("noise_resamples", sa.BigInteger(), nullable=False),
        sa.Column("reseeds", sa.Integer(), nullable=False),
        sa.Column("registered", sa.Boolean(), nullable=False),
        sa.Column("registered_at", UTCDateTime(), nullable=False),
        sa.Column("online", sa.Boolean(), nullable=False),
        sa.Column("last_seen", UTCDateTime(), nullable=True),
        sa.Column("steps", sa.BigInteger(), nullable=False),
        sa.Column("episodes", sa.Integer(), nullable=False),
        sa.Column("continuity_cost", sa.Float(), nullable=True),
        sa.Column("last_return", sa.Float(), nullable=True),
        sa.UniqueConstraint("run_id", "slot", name="uq_workers_run_slot"),
        sa.UniqueConstraint("run_id", "actor_id", name="uq_workers_run_actor"),
    )
    op.create_table(
        "episodes",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("run_id", sa.String(64), sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False),
        sa.Column("actor_id", sa.String(64), nullable=False),
        sa.Column("seq", sa.BigInteger(), nullable=False),
        sa.Column("episode", sa.BigInteger(), nullable=False),
        sa.Column("policy_version", sa.Integer(), nullable=False),
        sa.Column("steps_total", sa.BigInteger(), nullable=False),
        sa.Column("run_step", sa.BigInteger(), nullable=False),
        sa.Column("length", sa.Integer(), nullable=False),
        sa.Column("episode_return", sa.Float(), nullable=False),
        sa.Column("continuity_cost", sa.Float(), nullable=False),
        sa.Column("deterministic", sa.Boolean(), nullable=False),
        sa.Column("achieved_hz", sa.Float(), nullable=False),
        sa.Column("jitter_p99_ms", sa.Float(), nullable=False),
        sa.Column("dropped_batches", sa.BigInteger(), nullable=False),
        sa.Column("mean_abs_action_diff", sa.Float(), nullable=True),
        sa.Column("reward_primary", sa.Float(), nullable=True),
        sa.Column("reward_penalty", sa.Float(), nullable=True),
        sa.Column("noise_seed", sa.BigInteger(), nullable=True),
        sa.Column("noise_resamples", sa.BigInteger(), nullable=True),
        sa.Column("weights_timesteps", sa.BigInteger(), nullable=True),
        sa.Column("eval_at_step", sa.BigInteger(), nullable=True),
        sa.Column("received_at", UTCDateTime(), nullable=False),
    )
    op.create_index("ix_episodes_run_det_step", "episodes", ["run_id", "deterministic", "run_step"])
    op.create_table(
        "metric_points",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("run_id", sa.String(64), sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False),
        sa.Column("name", sa.String(256), nullable=False),
        sa.Column("step", sa.BigInteger(), nullable=False),
        sa.Column("value", sa.Float(), nullable=False),
        sa.Column("recorded_at", UTCDateTime(), nullable=False),
    )
    op.create_index("ix_metric_points_run_name_step", "metric_points", ["run_id", "name", "step"])


def downgrade() -> None:
    op.drop_index("ix_metric_points_run_name_step", table_name="metric_points")
    op.drop_table("metric_points")
    op.drop_index("ix_episodes_run_det_step", table_name="episodes")
    op.drop_table("episodes")
    op.drop_table("workers")
    op.drop_table("users")
    op.drop_index("ix_runs_state", table_name="runs")
    op.drop_index("ix_runs_env", table_name="runs")
    op.drop_table("runs")
