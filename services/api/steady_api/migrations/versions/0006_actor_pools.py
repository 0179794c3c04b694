"""users.actor_pool: the actor ids a robot token may register as, named by the operator (issue 15:
with Zenoh security a token that could take any free slot's id received that id's login, valid in
every run of the deployment). JSON list; null for tokens made before and for single-id tokens.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-24
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("users", sa.Column("actor_pool", sa.JSON(), nullable=True))


def downgrade() -> None:
    op.drop_column("users", "actor_pool")
