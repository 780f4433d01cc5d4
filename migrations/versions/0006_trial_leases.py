"""trial leases: which server process hosts which live trial (several workers, one database)

Revision ID: 0006_trial_leases
Revises: 0005_studies
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006_trial_leases"
down_revision = "0005_studies"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "live_workers",
        sa.Column("name", sa.String(length=128), nullable=False),
        sa.Column("host", sa.String(length=255), nullable=False),
        sa.Column("pid", sa.Integer(), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("name", name=op.f("pk_live_workers")),
    )
    op.create_index(op.f("ix_live_workers_expires_at"), "live_workers", ["expires_at"])
    op.create_table(
        "trial_leases",
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("worker", sa.String(length=128), nullable=False),
        sa.Column("acquired_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("request", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(
            ["trial_id"], ["trials.id"], name=op.f("fk_trial_leases_trial_id_trials"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("trial_id", name=op.f("pk_trial_leases")),
    )
    op.create_index(op.f("ix_trial_leases_worker"), "trial_leases", ["worker"])


def downgrade() -> None:
    op.drop_index(op.f("ix_trial_leases_worker"), table_name="trial_leases")
    op.drop_table("trial_leases")
    op.drop_index(op.f("ix_live_workers_expires_at"), table_name="live_workers")
    op.drop_table("live_workers")
