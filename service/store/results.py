"""The ``results`` table's rows: built from a solver result, written, and read back whole.

A result row holds the summary's scalar peaks as columns (:data:`SUMMARY_COLUMNS`) and the rest
of ``Result.summary()`` as JSON; :func:`full_summary` merges the two back. :func:`insert_results`
is the one write path, on SQLite and PostgreSQL alike: ``INSERT ... ON CONFLICT (case_id) DO
NOTHING`` sent as multi-row statements (SQLAlchemy's "insertmanyvalues"), so that a batch
delivered twice stores each case once, and the study's result counter is raised by the rows
really written, in the same transaction.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import update
from sqlalchemy.orm import Session

from service.settings import railquake_version
from service.store.db import dialect_insert
from service.store.models import ResultRow, Study, utcnow

#: summary keys stored as columns (solver name -> attribute of ResultRow); the JSON keeps the rest
SUMMARY_COLUMNS = (
    "status", "max_disp_m", "residual_disp_m", "max_abs_acc_m_s2", "max_force_N",
    "max_flange_force_N", "max_creep_force_N", "min_wheel_load_ratio", "n_steps", "dt",
    "newton_iterations",
)  # fmt: skip
_INTEGER = frozenset(("n_steps", "newton_iterations"))
#: the ``results`` table, and the column name of each ResultRow attribute (``max_force_N`` is
#: stored as ``max_force_n``)
_TABLE = ResultRow.__table__
_COLUMN = {attr: col.name for attr, col in ResultRow.__mapper__.columns.items()}


def _plain(v: Any) -> Any:
    """A summary value as JSON takes it: numpy scalars as Python ones, non-finite floats None."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def outcome(summary: dict[str, Any]) -> tuple[dict[str, Any], str, bool]:
    """(summary with non-finite floats as None, status, wheel_unloaded) of a ``Result.summary()``:
    a wheel was unloaded when the status says so, the result flags it, it records a time at zero
    load or its lowest wheel load ratio is at or below zero."""
    clean = {k: _plain(v) for k, v in summary.items()}
    g = clean.get
    status = str(g("status", "ok"))
    ratio = g("min_wheel_load_ratio")
    unloaded = (
        status == "wheel_unloaded"
        or bool(g("wheel_unloaded"))
        or g("unloaded_time_s") is not None
        or (ratio is not None and ratio <= 0.0)
    )
    return clean, status, bool(unloaded)


def _column_value(key: str, v: Any) -> Any:
    if v is None or key == "status":
        return v
    if key in _INTEGER:
        n = int(v)
        if n != v:
            raise ValueError(f"result: {key} = {v!r} is not a whole number")
        return n
    return float(v)


def result_row(
    case_id: int,
    study_id: int,
    result: Any,
    compute_s: float,
    compute_cpu_s: float | None = None,
    version: str | None = None,
    now: datetime | None = None,
) -> dict[str, Any]:
    """The ``results`` row of a solver result (``Result.summary()`` gives its values), keyed by
    column name. Times in s; ``version`` defaults to this railquake's, ``now`` to the current
    time; non-finite floats become None (NULL)."""
    summary, status, unloaded = outcome(result.summary())
    row: dict[str, Any] = {_COLUMN[k]: _column_value(k, summary.get(k)) for k in SUMMARY_COLUMNS}
    row.update(
        case_id=int(case_id),
        study_id=int(study_id),
        status=status,
        wheel_unloaded=unloaded,
        max_disp_m=row["max_disp_m"] or 0.0,
        compute_s=compute_s,
        compute_cpu_s=compute_cpu_s,
        railquake_version=version or railquake_version(),
        summary={k: v for k, v in summary.items() if k not in SUMMARY_COLUMNS or v is None},
        created_at=now or utcnow(),
    )
    return row


def full_summary(row: ResultRow) -> dict[str, Any]:
    """``Result.summary()`` of a stored result: its column values merged with its JSON."""
    out = {k: getattr(row, k) for k in SUMMARY_COLUMNS if getattr(row, k) is not None}
    out.update(row.summary or {})
    return out


def insert_results(session: Session, study_id: int, rows: list[dict[str, Any]]) -> int:
    """Insert the result rows of study ``study_id`` (from :func:`result_row`), doing nothing for
    a case that has one already, and add the rows written to the study's ``n_results``, in the
    caller's transaction; return the rows written."""
    if not rows:
        return 0
    stmt = (
        dialect_insert(session, _TABLE)
        .on_conflict_do_nothing(index_elements=["case_id"])
        .returning(_TABLE.c.case_id)
    )
    n = len(session.execute(stmt, rows).all())
    if n:
        add_results(session, study_id, n)
    return n


def add_results(session: Session, study_id: int, n: int) -> tuple[int, int]:
    """Add ``n`` to the result counter of study ``study_id`` in the caller's transaction (the
    one that stored the rows, so the counter is exact); return (n_results, n_cases) after it.

    The update locks the study's row until the transaction ends: concurrent batches of a study
    add in turn, and each sees the count including every batch committed before it.
    """
    row = session.execute(
        update(Study)
        .where(Study.id == study_id)
        .values(n_results=Study.n_results + n)
        .returning(Study.n_results, Study.n_cases)
        .execution_options(synchronize_session=False)
    ).one()
    return int(row[0]), int(row[1])
