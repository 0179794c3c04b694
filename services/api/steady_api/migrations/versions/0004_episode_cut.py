"""episodes.cut: whether a stop, pause, estop or step limit ended the episode rather than the env
(protocol version 5's `EpisodeReport.cut`); null for the rows recorded before.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-23
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("episodes", sa.Column("cut", sa.Boolean(), nullable=True))


def downgrade() -> None:
    op.drop_column("episodes", "cut")
