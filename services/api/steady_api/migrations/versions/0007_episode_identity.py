"""An index on episodes (run_id, actor_id, seq): the recorder looks a report up before it stores it,
so that the reports caught up from a run's episodes.csv after an api restart and the same reports
received live are stored once (issue 18).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-24
"""

from __future__ import annotations

from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_index("ix_episodes_run_actor_seq", "episodes", ["run_id", "actor_id", "seq"])


def downgrade() -> None:
    op.drop_index("ix_episodes_run_actor_seq", table_name="episodes")
