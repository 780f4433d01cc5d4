"""experimenter accounts, login sessions, console actions

Revision ID: 0003_experimenters
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003_experimenters"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "experimenters",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("email", sa.String(length=254), nullable=False),
        sa.Column("password_hash", sa.String(length=255), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_login_at", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_experimenters")),
        sa.UniqueConstraint("email", name=op.f("uq_experimenters_email")),
    )
    op.create_table(
        "experimenter_sessions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("token_hash", sa.String(length=64), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_seen_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("client", sa.String(length=64), nullable=True),
        sa.ForeignKeyConstraint(
            ["experimenter_id"],
            ["experimenters.id"],
            name=op.f("fk_experimenter_sessions_experimenter_id_experimenters"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_experimenter_sessions")),
        sa.UniqueConstraint("token_hash", name=op.f("uq_experimenter_sessions_token_hash")),
    )
    with op.batch_alter_table("experimenter_sessions", schema=None) as batch_op:
        batch_op.create_index(
            "ix_experimenter_sessions_experimenter", ["experimenter_id"], unique=False
        )
    op.create_table(
        "console_actions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("experimenter", sa.String(length=254), nullable=False),
        sa.Column("action", sa.String(length=40), nullable=False),
        sa.Column("target_kind", sa.String(length=20), nullable=False),
        sa.Column("target", sa.String(length=64), nullable=False),
        sa.Column("study", sa.String(length=64), nullable=True),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_console_actions")),
    )
    with op.batch_alter_table("console_actions", schema=None) as batch_op:
        batch_op.create_index("ix_console_actions_target", ["target_kind", "target"], unique=False)


def downgrade() -> None:
    op.drop_table("console_actions")
    with op.batch_alter_table("experimenter_sessions", schema=None) as batch_op:
        batch_op.drop_index("ix_experimenter_sessions_experimenter")
    op.drop_table("experimenter_sessions")
    op.drop_table("experimenters")
