"""workers.refusal and refused_at: the reason a robot gave for refusing its assignment (its
allow-list, or an env it cannot make) and when (issue 16: the run stayed "running" while every robot
exited 2, and nobody said why).

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-24
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from steady_api.models import UTCDateTime

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("workers") as batch:
        batch.add_column(sa.Column("refusal", sa.Text(), nullable=True))
        batch.add_column(sa.Column("refused_at", UTCDateTime(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("workers") as batch:
        batch.drop_column("refused_at")
        batch.drop_column("refusal")
