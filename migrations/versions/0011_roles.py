"""roles: admins, per-study members (owner, collaborator, viewer), one-time password resets

Revision ID: 0011_roles
Revises: 0010_disconnect_policy
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0011_roles"
down_revision = "0010_disconnect_policy"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # every account from before roles could do everything: it stays an admin
    with op.batch_alter_table("experimenters") as batch:
        batch.add_column(
            sa.Column("is_admin", sa.Boolean(), server_default=sa.true(), nullable=False)
        )
    op.create_table(
        "study_members",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("granted_by", sa.String(length=254), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["experimenter_id"],
            ["experimenters.id"],
            ondelete="CASCADE",
            name=op.f("fk_study_members_experimenter_id_experimenters"),
        ),
        sa.ForeignKeyConstraint(
            ["study_id"],
            ["studies.id"],
            ondelete="CASCADE",
            name=op.f("fk_study_members_study_id_studies"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_study_members")),
        sa.UniqueConstraint("study_id", "experimenter_id", name=op.f("uq_study_members_study_id")),
    )
    op.create_index(op.f("ix_study_members_experimenter_id"), "study_members", ["experimenter_id"])
    op.create_table(
        "password_resets",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("token_hash", sa.String(length=64), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.Column("created_by", sa.String(length=254), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("used_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["experimenter_id"],
            ["experimenters.id"],
            ondelete="CASCADE",
            name=op.f("fk_password_resets_experimenter_id_experimenters"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_password_resets")),
        sa.UniqueConstraint("token_hash", name=op.f("uq_password_resets_token_hash")),
    )
    op.create_index(
        op.f("ix_password_resets_experimenter_id"), "password_resets", ["experimenter_id"]
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_password_resets_experimenter_id"), table_name="password_resets")
    op.drop_table("password_resets")
    op.drop_index(op.f("ix_study_members_experimenter_id"), table_name="study_members")
    op.drop_table("study_members")
    with op.batch_alter_table("experimenters") as batch:
        batch.drop_column("is_admin")
