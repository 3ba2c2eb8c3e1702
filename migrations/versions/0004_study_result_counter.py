"""studies.n_results: the number of stored results, kept by the transaction that stores them
(a batch's completion check and the progress read one row instead of counting the results)

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("n_results", sa.Integer(), nullable=False, server_default="0")
        )
    op.execute(
        "UPDATE studies SET n_results = "
        "(SELECT count(*) FROM results WHERE results.study_id = studies.id)"
    )


def downgrade() -> None:
    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.drop_column("n_results")
