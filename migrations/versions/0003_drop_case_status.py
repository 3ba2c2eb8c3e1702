"""cases.status dropped: a case is done when it has a result (the column was a second copy of
that fact, written by an UPDATE of every case of every batch)

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("cases", schema=None) as batch_op:
        batch_op.drop_column("status")


def downgrade() -> None:
    with op.batch_alter_table("cases", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("status", sa.String(16), nullable=False, server_default="pending")
        )
    op.execute(
        "UPDATE cases SET status = 'done' "
        "WHERE EXISTS (SELECT 1 FROM results WHERE results.case_id = cases.id)"
    )
