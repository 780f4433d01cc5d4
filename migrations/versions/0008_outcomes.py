"""outcomes: how each participation ended (and its code), and visitors turned away before consent

Revision ID: 0008_outcomes
Revises: 0007_login_throttle
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0008_outcomes"
down_revision = "0007_login_throttle"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("study_participants", schema=None) as batch_op:
        batch_op.add_column(sa.Column("outcome", sa.String(length=32), nullable=True))
        batch_op.add_column(sa.Column("outcome_code", sa.String(length=64), nullable=True))
    # participations that ended before outcomes were stored: the outcome their status implies
    op.execute(
        "UPDATE study_participants SET outcome = CASE status "
        "WHEN 'completed' THEN 'completed' WHEN 'withdrawn' THEN 'withdrawn' "
        "WHEN 'dropped' THEN 'timed_out' WHEN 'excluded' THEN CASE WHEN attention_failures > 0 THEN 'failed_attention' END END, "
        "outcome_code = CASE status WHEN 'completed' THEN completion_code END "
        "WHERE status <> 'active'"
    )
    op.create_table(
        "visitor_outcomes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study", sa.String(length=64), nullable=False),
        sa.Column("outcome", sa.String(length=32), nullable=False),
        sa.Column("reason", sa.String(length=64), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_visitor_outcomes")),
    )
    op.create_index("ix_visitor_outcomes_study", "visitor_outcomes", ["study", "outcome"])


def downgrade() -> None:
    op.drop_index("ix_visitor_outcomes_study", table_name="visitor_outcomes")
    op.drop_table("visitor_outcomes")
    with op.batch_alter_table("study_participants", schema=None) as batch_op:
        batch_op.drop_column("outcome_code")
        batch_op.drop_column("outcome")
