"""episodes.intervened_steps: how many of the episode's steps an intervention source commanded
(protocol version 7's `EpisodeReport.intervened_steps`); null for the rows recorded before.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-24
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("episodes", sa.Column("intervened_steps", sa.BigInteger(), nullable=True))


def downgrade() -> None:
    op.drop_column("episodes", "intervened_steps")
