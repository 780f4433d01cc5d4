"""interaction events: tab hidden/shown, blur/focus, fullscreen, resize, round trips

Revision ID: 0009_interactions
Revises: 0008_outcomes
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0009_interactions"
down_revision = "0008_outcomes"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "interaction_events",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("page", sa.String(length=64), nullable=False),
        sa.Column("kind", sa.String(length=24), nullable=False),
        sa.Column("tick", sa.Integer(), nullable=True),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("width", sa.Integer(), nullable=True),
        sa.Column("height", sa.Integer(), nullable=True),
        sa.Column("client_ms", sa.Float(), nullable=True),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["participant_id"],
            ["study_participants.id"],
            name=op.f("fk_interaction_events_participant_id_study_participants"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_interaction_events")),
    )
    op.create_index("ix_interaction_events_participant", "interaction_events", ["participant_id"])


def downgrade() -> None:
    op.drop_index("ix_interaction_events_participant", table_name="interaction_events")
    op.drop_table("interaction_events")
