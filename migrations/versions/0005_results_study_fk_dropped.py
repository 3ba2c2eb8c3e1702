"""results.study_id keeps its index but loses its foreign key: the case foreign key already ties
a result to its case, and the case to its study, with cascading deletes along that path; the
second check on every inserted row was a third of PostgreSQL's per-row cost of storing results

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

#: names for SQLite's unnamed constraints in batch mode (PostgreSQL's are reflected)
NAMING = {"fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s"}


def _study_fk_name() -> str | None:
    for fk in sa.inspect(op.get_bind()).get_foreign_keys("results"):
        if fk["constrained_columns"] == ["study_id"]:
            return fk["name"] or "fk_results_study_id_studies"
    return None


def upgrade() -> None:
    name = _study_fk_name()
    if name is None:
        return
    with op.batch_alter_table("results", naming_convention=NAMING) as batch_op:
        batch_op.drop_constraint(name, type_="foreignkey")


def downgrade() -> None:
    with op.batch_alter_table("results", naming_convention=NAMING) as batch_op:
        batch_op.create_foreign_key(
            "results_study_id_fkey", "studies", ["study_id"], ["id"], ondelete="CASCADE"
        )
