"""PostgreSQL: the results' reference to their case is checked once per statement instead of
once per row. The row-level foreign key ran a locking look-up (``SELECT ... FOR KEY SHARE``)
for every stored row: 5.4 of 9.1 us of server CPU per row of a batch's ``COPY`` (measured on
56,160 rows in 16 batches). Triggers on transition tables keep the same guarantees for a
batch's worth of rows at 1.6 us a row:

- ``results_have_cases`` (after INSERT or UPDATE on ``results``, per statement): every new row's
  case exists and belongs to the row's study (the foreign key did not check the second), or
  the statement fails with SQLSTATE 23503 (foreign_key_violation, an IntegrityError) as before.
  It first takes a KEY SHARE lock on the rows' studies, so a concurrent deletion of the study
  (or of its cases, see below) waits for the storing transaction to end, and a storing
  transaction that comes after a deletion sees it and fails.
- ``cases_take_their_results`` (after DELETE on ``cases``, per statement): the cases' results go
  with them (the foreign key's ON DELETE CASCADE), after an UPDATE lock on their studies, which
  waits for any transaction still storing results of the study.
- ``cases_keep_their_ids`` (before UPDATE OF id on ``cases``, per row, only when the id changes):
  a case keeps its id (stricter than the foreign key, which let a case without a result change
  it; railquake never does, and the check needs no lock and no look-up).
- ``cases_truncated`` (after TRUNCATE on ``cases``): refused while ``results`` has rows, as the
  foreign key refused it (``TRUNCATE cases, results`` works).

The functions run with ``search_path`` set to the tables' schema (a temporary table named
``cases`` cannot stand in for the real one). The guarantees hold under READ COMMITTED, the
isolation railquake's sessions use (a REPEATABLE READ deletion could miss a result committed
after its snapshot, where the foreign key raised a serialization failure).

The functions plan their look-ups as the foreign key does, one primary-key probe per row
(seq scans, hash and merge joins off, the study compared off-index): a plan made while
``cases`` was small, and cached by the session, otherwise read every case of the study for
every row (5-9 s a batch of the benchmark study, measured).

SQLite keeps its foreign key (its check is an index look-up without locks). The model declares
the foreign key; ``migrations/env.py`` leaves it out of the autogenerate comparison on
PostgreSQL.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

#: the name PostgreSQL gives the foreign key of results.case_id (restored by the downgrade)
FK_NAME = "results_case_id_fkey"

UPGRADE_SQL = [
    """
    CREATE FUNCTION railquake_results_have_cases() RETURNS trigger LANGUAGE plpgsql
    {settings} AS $$
    DECLARE
        n_studies integer;
        n_locked integer;
        orphan record;
    BEGIN
        SELECT count(DISTINCT study_id) INTO n_studies FROM new_results;
        -- KEY SHARE: a deletion of the study or of its cases waits for this transaction
        SELECT count(*) INTO n_locked FROM (
            SELECT 1 FROM studies WHERE id IN (SELECT study_id FROM new_results)
            ORDER BY id FOR KEY SHARE
        ) AS locked;
        IF n_locked < n_studies THEN
            RAISE EXCEPTION 'insert or update on table "results" violates its reference to "cases"'
                USING ERRCODE = 'foreign_key_violation',
                      DETAIL = 'The study of a result is not present in table "studies".';
        END IF;
        SELECT n.case_id, n.study_id INTO orphan FROM new_results AS n
        WHERE NOT EXISTS (
            -- "+ 0": the case is looked up by its key alone (a plan cached while the table
            -- was small could pick the study's index and read all its cases for every row)
            SELECT 1 FROM cases AS c WHERE c.id = n.case_id AND c.study_id + 0 = n.study_id
        ) LIMIT 1;
        IF FOUND THEN
            RAISE EXCEPTION 'insert or update on table "results" violates its reference to "cases"'
                USING ERRCODE = 'foreign_key_violation',
                      DETAIL = format('Key (case_id, study_id)=(%s, %s) is not present in '
                                      'table "cases".', orphan.case_id, orphan.study_id);
        END IF;
        RETURN NULL;
    END $$
    """,
    # two triggers of one function: PostgreSQL refuses transition tables on a trigger of more
    # than one event ("AFTER INSERT OR UPDATE")
    """
    CREATE TRIGGER results_have_cases AFTER INSERT ON results
    REFERENCING NEW TABLE AS new_results
    FOR EACH STATEMENT EXECUTE FUNCTION railquake_results_have_cases()
    """,
    """
    CREATE TRIGGER results_have_cases_after_update AFTER UPDATE ON results
    REFERENCING NEW TABLE AS new_results
    FOR EACH STATEMENT EXECUTE FUNCTION railquake_results_have_cases()
    """,
    """
    CREATE FUNCTION railquake_cases_take_their_results() RETURNS trigger LANGUAGE plpgsql
    {settings} AS $$
    BEGIN
        -- waits for the transactions storing results of these studies (their KEY SHARE locks);
        -- a study deleted by this transaction (the cascade from studies) is not locked again
        PERFORM 1 FROM studies WHERE id IN (SELECT study_id FROM old_cases)
        ORDER BY id FOR UPDATE;
        DELETE FROM results AS r USING old_cases AS o WHERE r.case_id = o.id;
        RETURN NULL;
    END $$
    """,
    """
    CREATE TRIGGER cases_take_their_results AFTER DELETE ON cases
    REFERENCING OLD TABLE AS old_cases
    FOR EACH STATEMENT EXECUTE FUNCTION railquake_cases_take_their_results()
    """,
    """
    CREATE FUNCTION railquake_cases_keep_their_ids() RETURNS trigger LANGUAGE plpgsql
    {settings} AS $$
    BEGIN
        RAISE EXCEPTION 'update on table "cases" changes the id of case %', OLD.id
            USING ERRCODE = 'foreign_key_violation',
                  HINT = 'A case keeps its id (its result refers to it).';
    END $$
    """,
    """
    CREATE TRIGGER cases_keep_their_ids BEFORE UPDATE OF id ON cases
    FOR EACH ROW WHEN (OLD.id IS DISTINCT FROM NEW.id)
    EXECUTE FUNCTION railquake_cases_keep_their_ids()
    """,
    """
    CREATE FUNCTION railquake_cases_truncated() RETURNS trigger LANGUAGE plpgsql
    {settings} AS $$
    BEGIN
        IF EXISTS (SELECT 1 FROM results) THEN
            RAISE EXCEPTION 'cannot truncate table "cases": table "results" refers to it'
                USING ERRCODE = 'feature_not_supported',
                      HINT = 'Truncate table "results" at the same time.';
        END IF;
        RETURN NULL;
    END $$
    """,
    """
    CREATE TRIGGER cases_truncated AFTER TRUNCATE ON cases
    FOR EACH STATEMENT EXECUTE FUNCTION railquake_cases_truncated()
    """,
]

DOWNGRADE_SQL = [
    "DROP TRIGGER cases_truncated ON cases",
    "DROP FUNCTION railquake_cases_truncated()",
    "DROP TRIGGER cases_keep_their_ids ON cases",
    "DROP FUNCTION railquake_cases_keep_their_ids()",
    "DROP TRIGGER cases_take_their_results ON cases",
    "DROP FUNCTION railquake_cases_take_their_results()",
    "DROP TRIGGER results_have_cases_after_update ON results",
    "DROP TRIGGER results_have_cases ON results",
    "DROP FUNCTION railquake_results_have_cases()",
]


def _case_fk_name() -> str | None:
    for fk in sa.inspect(op.get_bind()).get_foreign_keys("results"):
        if fk["constrained_columns"] == ["case_id"]:
            return str(fk["name"])
    return None


def upgrade() -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    name = _case_fk_name()
    if name is not None:
        op.drop_constraint(name, "results", type_="foreignkey")
    # the tables by name in this schema alone (no temporary table can stand in for them), and
    # the look-ups planned as key probes whatever the tables' size when the plan is cached
    schema = op.get_bind().execute(sa.text("SELECT current_schema()")).scalar()
    settings = (
        f"SET search_path = {schema}, pg_temp "
        "SET enable_seqscan = off SET enable_hashjoin = off SET enable_mergejoin = off"
    )
    for sql in UPGRADE_SQL:
        op.execute(sql.replace("{settings}", settings))


def downgrade() -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    orphans = (
        op.get_bind()
        .execute(
            sa.text(
                "SELECT count(*) FROM results AS r "
                "WHERE NOT EXISTS (SELECT 1 FROM cases AS c WHERE c.id = r.case_id)"
            )
        )
        .scalar()
    )
    if orphans:
        raise RuntimeError(
            f"downgrade 0007: {orphans} results have no case (left by a truncate with the "
            "triggers disabled?); delete them first: DELETE FROM results AS r WHERE NOT EXISTS "
            "(SELECT 1 FROM cases AS c WHERE c.id = r.case_id)"
        )
    for sql in DOWNGRADE_SQL:
        op.execute(sql)
    op.create_foreign_key(FK_NAME, "results", "cases", ["case_id"], ["id"], ondelete="CASCADE")
