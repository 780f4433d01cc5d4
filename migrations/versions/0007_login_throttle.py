"""login throttle: login attempts per address and account, shared by every worker

Revision ID: 0007_login_throttle
Revises: 0006_trial_leases
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007_login_throttle"
down_revision = "0006_trial_leases"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "login_throttle",
        sa.Column("key", sa.String(length=400), nullable=False),
        sa.Column("period", sa.Integer(), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("previous_attempts", sa.Integer(), nullable=False),
        sa.PrimaryKeyConstraint("key", name=op.f("pk_login_throttle")),
    )


def downgrade() -> None:
    op.drop_table("login_throttle")
