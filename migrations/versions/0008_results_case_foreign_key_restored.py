"""PostgreSQL: the results' foreign key to their case is back, and migration 0007's triggers are
gone. The triggers saved about 4 us of server CPU per stored row (about 1 % of a simplified
case, nothing of a detailed one) at the price of plpgsql functions with planner overrides, a
different integrity mechanism on each database, and one 8x regression met already (a cached
plan). Both databases now check a result's case with the same foreign key
(``results.case_id -> cases.id ON DELETE CASCADE``), as the model declares.

The upgrade is 0007's downgrade (it refuses to run while a result has no case, naming the
statement that deletes them); the downgrade is 0007's upgrade.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-18
"""

from __future__ import annotations

import importlib
from types import ModuleType

from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def _m0007() -> ModuleType:
    return importlib.import_module("migrations.versions.0007_results_case_check_per_statement")


def upgrade() -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    _m0007().downgrade()


def downgrade() -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    _m0007().upgrade()
