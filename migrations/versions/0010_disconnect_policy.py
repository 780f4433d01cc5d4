"""trials.on_disconnect: the disconnect policy of a trial (grace period and action)

Revision ID: 0010_disconnect_policy
Revises: 0009_interactions
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0010_disconnect_policy"
down_revision = "0009_interactions"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("trials") as batch:
        batch.add_column(sa.Column("on_disconnect", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("trials") as batch:
        batch.drop_column("on_disconnect")
