"""latent trust of synthetic participants

Revision ID: 0004_latent_trust
Revises: 0003_experimenters
Create Date: 2026-12-16 15:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004_latent_trust"
down_revision = "0003_experimenters"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "latent_trust",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("robot", sa.String(length=16), nullable=False),
        sa.Column("window", sa.Integer(), nullable=False),
        sa.Column("t_start", sa.Float(), nullable=False),
        sa.Column("t_end", sa.Float(), nullable=False),
        sa.Column("trust_mean", sa.Float(), nullable=False),
        sa.Column("trust_end", sa.Float(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["trial_id"], ["trials.id"], name=op.f("fk_latent_trust_trial_id_trials")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_latent_trust")),
        sa.UniqueConstraint("trial_id", "robot", "window", name=op.f("uq_latent_trust_trial_id")),
    )


def downgrade() -> None:
    op.drop_table("latent_trust")
