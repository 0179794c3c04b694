"""users.actor_id: a robot token bound to one actor id; workers.user_id: the robot token that
registered the worker (issue 15: one robot's token registered as another robot and got its Zenoh
login). Null for the rows created before.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-23
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("users", sa.Column("actor_id", sa.String(64), nullable=True))
    with op.batch_alter_table("workers") as batch:
        batch.add_column(sa.Column("user_id", sa.Integer(), nullable=True))
        batch.create_foreign_key("fk_workers_user", "users", ["user_id"], ["id"], ondelete="SET NULL")


def downgrade() -> None:
    with op.batch_alter_table("workers") as batch:
        batch.drop_constraint("fk_workers_user", type_="foreignkey")
        batch.drop_column("user_id")
    op.drop_column("users", "actor_id")
