"""The batch function: load a batch of cases, run the solver, upsert the results (idempotent).

:func:`run_batch` is a plain function (no broker): the Celery task and the local process pool
both call it. It is safe to run twice: cases that already have a result are skipped, and results
are written with an insert that does nothing on an existing case key, so a redelivered batch
changes nothing. A batch refuses to run when the study was created by another railquake version
or when its stored definition hash differs from the one it was dispatched with (results are
never mixed across versions or definitions). :func:`compute_case` reruns one case
deterministically from the study definition (the API uses it for time histories).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any, cast

from sqlalchemy import Table, delete, func, select, update
from sqlalchemy.orm import Session

from service.expansion import CaseCoords
from service.models import BatchStart, Case, MotionRow, ResultRow, Study, utcnow
from service.settings import get_settings, railquake_version
from service.study_schema import StudyDefinition


class BatchError(RuntimeError):
    """A batch that cannot run (permanent: retrying will not help)."""


class StudyNotFound(BatchError):
    """The study of a batch is not in this worker's database."""


class VersionMismatch(BatchError):
    """The study was created by another railquake version or with another definition."""


@dataclass
class BatchReport:
    """What one :func:`run_batch` call did. Times in s."""

    study_id: int
    batch: int
    n_cases: int = 0
    n_computed: int = 0
    n_written: int = 0
    skipped: str | None = None
    solver_s: float = 0.0
    solver_cpu_s: float = 0.0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    study_done: bool = False


# ----------------------------------------------------------------------------- solver glue
def _solver_missing(what: str) -> RuntimeError:
    return RuntimeError(
        f"{what} is not available in this railquake version ({railquake_version()})"
    )


@lru_cache(maxsize=512)
def _sine_motion(period: float, amplitude_gal: float, cycles: int, ramp: float, free: float):  # type: ignore[no-untyped-def]
    import solver

    return solver.Motion.sine(
        period, amplitude_gal, cycles=cycles, ramp_cycles=ramp, free_vibration=free
    )


@lru_cache(maxsize=1024)
def _structure(
    T_eq: float, w_s: float, k_hy: float, k_hmax: float, hysteresis: str, damping: float
):  # type: ignore[no-untyped-def]
    """solver.Structure (frozen) of one grid point; a study has at most 100 × 100 of them, and
    consecutive cases share one (the expansion order is model, motion, T_eq, w_s)."""
    import solver

    return solver.Structure(
        T_eq, w_s, k_hy=k_hy, k_hmax=k_hmax, hysteresis=hysteresis, damping=damping
    )


@lru_cache(maxsize=64)
def _design_motion(name: str):  # type: ignore[no-untyped-def]
    try:
        from solver import design_motions
    except ImportError:
        raise _solver_missing("the design-motion suite (solver.design_motions)") from None
    return design_motions.get(name)


@lru_cache(maxsize=16)
def _vehicle(preset: str, overrides: tuple[tuple[str, float], ...]):  # type: ignore[no-untyped-def]
    import solver

    vehicle_cls = getattr(solver, "Vehicle", None)
    if vehicle_cls is None:
        try:
            from solver.vehicle import Vehicle as vehicle_cls  # type: ignore[no-redef]
        except ImportError:
            raise _solver_missing("the detailed model's vehicle (solver.Vehicle)") from None
    factory = getattr(vehicle_cls, preset, None)
    if factory is None:
        raise ValueError(f"vehicle.preset: unknown preset {preset!r}")
    v = factory()
    if overrides:
        names = {f.name for f in dataclasses.fields(v)}
        bad = [k for k, _ in overrides if k not in names]
        if bad:
            raise ValueError(
                f"vehicle.overrides: unknown field(s) {', '.join(bad)}; "
                f"allowed: {', '.join(sorted(names))}"
            )
        v = dataclasses.replace(v, **dict(overrides))
    return v


def vehicle_for(defn: StudyDefinition) -> Any:
    """The solver.Vehicle of a study (preset with overrides applied)."""
    return _vehicle(defn.vehicle.preset, tuple(sorted(defn.vehicle.overrides.items())))


def run_detailed_fn() -> Callable[..., Any]:
    """solver.run_detailed, or a clear RuntimeError while the detailed model is missing."""
    import solver

    fn: Callable[..., Any] | None = getattr(solver, "run_detailed", None)
    if fn is not None:
        return fn
    try:
        from solver.detailed import run_detailed
    except ImportError:
        raise _solver_missing("the detailed model (solver.run_detailed)") from None
    return run_detailed


def motion_from_row(row: MotionRow) -> Any:
    """A solver.Motion from a stored motion row (samples in the row's units)."""
    import numpy as np

    import solver

    samples = np.frombuffer(row.samples, dtype=np.dtype(row.dtype)).astype(np.float64)
    return solver.Motion.from_array(
        samples, row.dt, unit=row.units, name=row.name, kind=row.kind, motion_id=row.id
    )


def build_motion(
    defn: StudyDefinition, c: CaseCoords, records: Callable[[int], Any] | None = None
) -> Any:
    """The input motion of case ``c`` (solver.Motion, m/s^2). ``records(id)`` gives a stored one."""
    if c.wave == "sine":
        s = defn.suites.sine
        if s is None:
            raise ValueError("case: a sine case in a study without a sine suite")
        return _sine_motion(
            c.period_s, c.amplitude_gal, s.cycles, s.ramp_cycles, s.free_vibration_s
        )
    if c.wave.startswith("design:"):
        return _design_motion(c.wave.removeprefix("design:"))
    if c.wave.startswith("record:"):
        if records is None:
            raise ValueError(f"case: {c.wave} needs the stored motions")
        return records(int(c.wave.removeprefix("record:")))
    raise ValueError(f"case: unknown wave {c.wave!r}")


def compute_case(
    defn: StudyDefinition,
    c: CaseCoords,
    records: Callable[[int], Any] | None = None,
    record: bool = False,
) -> Any:
    """Run one case (solver.Result or DetailedResult); ``record=True`` keeps time histories."""
    import solver

    st = defn.structure
    structure = _structure(c.T_eq, c.w_s, st.k_hy, st.k_hmax, st.hysteresis, st.damping)
    motion = build_motion(defn, c, records)
    dt = defn.solver.dt
    if c.model == "simplified":
        return solver.run_simplified(structure, motion, dt=dt, record=record)
    if c.model == "detailed":
        run = run_detailed_fn()
        return run(
            structure,
            motion,
            vehicle=vehicle_for(defn),
            dt=dt,
            record=record,
            keep_on_track=defn.vehicle.keep_on_track,
        )
    raise ValueError(f"case: unknown model {c.model!r}")


# ----------------------------------------------------------------------------- storage
_INF = float("inf")

RESULT_COLUMNS = (
    "case_id", "study_id", "status", "wheel_unloaded", "max_disp_m", "residual_disp_m",
    "max_abs_acc_m_s2", "max_force_n", "max_flange_force_n", "max_creep_force_n",
    "min_wheel_load_ratio", "n_steps", "dt", "newton_iterations", "compute_s", "compute_cpu_s",
    "railquake_version", "summary", "created_at",
)  # fmt: skip


def _outcome(result: Any) -> tuple[dict[str, Any], str, bool]:
    """(summary with non-finite floats as None, status, wheel_unloaded) of a solver result."""
    summary = result.summary()
    for k, v in summary.items():
        if isinstance(v, float) and (v != v or v == _INF or v == -_INF):  # numpy's too
            summary[k] = None
    g = summary.get
    status = str(g("status", "ok"))
    ratio = g("min_wheel_load_ratio")
    unloaded = (
        status == "wheel_unloaded"
        or bool(g("wheel_unloaded"))
        or g("unloaded_time_s") is not None
        or (ratio is not None and ratio <= 0.0)
    )
    return summary, status, bool(unloaded)


#: summary keys stored as columns (solver name -> column name); the JSON summary keeps the rest
SUMMARY_COLUMNS = {
    "status": "status",
    "max_disp_m": "max_disp_m",
    "residual_disp_m": "residual_disp_m",
    "max_abs_acc_m_s2": "max_abs_acc_m_s2",
    "max_force_N": "max_force_n",
    "max_flange_force_N": "max_flange_force_n",
    "max_creep_force_N": "max_creep_force_n",
    "min_wheel_load_ratio": "min_wheel_load_ratio",
    "n_steps": "n_steps",
    "dt": "dt",
    "newton_iterations": "newton_iterations",
}


def _extras(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary entries that have no column (or whose value is None), for the JSON column."""
    cols = SUMMARY_COLUMNS
    return {k: v for k, v in summary.items() if k not in cols or v is None}


def full_summary(row: Any) -> dict[str, Any]:
    """Result.summary() of a stored result: its column-backed values merged with its JSON.

    ``row`` is a ResultRow (attribute names as the solver's: ``max_force_N``).
    """
    out = {k: getattr(row, k) for k in SUMMARY_COLUMNS if getattr(row, k) is not None}
    out.update(row.summary or {})
    return out


#: the fields of solver.Result in declaration order, for which :func:`_fast_values` is written
_RESULT_FIELDS = (
    "max_disp_m", "residual_disp_m", "max_abs_acc_m_s2", "status", "n_steps", "dt",
    "max_force_N", "newton_iterations", "energy", "history", "extra",
)  # fmt: skip
_NULLABLE = ("max_disp_m", "residual_disp_m", "max_abs_acc_m_s2", "dt", "max_force_N")


@lru_cache(maxsize=1)
def _plain_result_class() -> type[Any] | None:
    """solver.Result if its fields are still those :func:`_fast_values` knows, else None (the
    generic path through ``Result.summary()`` is then used for every result)."""
    import solver

    cls = solver.Result
    names = tuple(f.name for f in dataclasses.fields(cls))
    return cls if names == _RESULT_FIELDS else None


def _fast_values(
    case_id: int,
    study_id: int,
    result: Any,
    compute_s: float,
    compute_cpu_s: float | None,
    version: str,
    summary_out: Callable[[dict[str, Any]], Any],
    stamp: Any,
) -> tuple[Any, ...] | None:
    """:func:`_values` of a plain solver.Result (the simplified model) read from its attributes,
    without building ``Result.summary()`` and filtering it: the same columns and the same JSON
    summary. None when the result is of another kind (subclass, ``extra`` entries, non-float
    scalars), which then takes the generic path."""
    if result.__class__ is not _plain_result_class() or result.extra:
        return None
    status, n_steps, iters = result.status, result.n_steps, result.newton_iterations
    if status.__class__ is not str or n_steps.__class__ is not int or iters.__class__ is not int:
        return None
    vals = [result.max_disp_m, result.residual_disp_m, result.max_abs_acc_m_s2, result.dt,
            result.max_force_N]  # fmt: skip
    energy = result.energy
    extras: dict[str, Any] = {}
    for i, v in enumerate(vals):
        if v.__class__ is not float:
            return None
        if v - v != 0.0:  # NaN or ±inf: NULL, and the key kept in the JSON summary
            vals[i] = None
            extras[_NULLABLE[i]] = None
    summary: Any = None
    if summary_out is dumps_summary and not extras:
        # the JSON text is the energy terms alone (as floats), written with a template
        terms = tuple(float(e) for e in energy.values())
        total = sum(terms)
        if total - total == 0.0:  # every term finite (else NaN/inf: the dict path below)
            keys = tuple(energy)
            tmpl = _ENERGY_JSON.get(keys) or _energy_template(keys)
            summary = tmpl % terms
    if summary is None:
        for k, e in energy.items():
            e = float(e)
            extras[f"energy_{k}"] = e if e - e == 0.0 else None
        summary = summary_out(extras)
    d, r, a, dt, f = vals
    return (
        case_id, study_id, status, status == "wheel_unloaded", d or 0.0, r, a, f, None, None,
        None, n_steps, dt, iters, compute_s, compute_cpu_s, version, summary, stamp,
    )  # fmt: skip


_ENERGY_JSON: dict[tuple[Any, ...], str] = {}


def _energy_template(keys: tuple[Any, ...]) -> str:
    """The JSON text of a summary holding only the energy terms ``keys``, with a ``%r`` for each
    value (a float's repr is its JSON text; the keys escaped as the json module does)."""
    items = [_ENCODE(f"energy_{k}").replace("%", "%%") + ": %r" for k in keys]
    tmpl = "{" + ", ".join(items) + "}"
    if len(_ENERGY_JSON) < 64:
        _ENERGY_JSON[keys] = tmpl
    return tmpl


_ENCODE = json.JSONEncoder(allow_nan=False).encode
_KEY_TEXT: dict[str, str] = {}


def dumps_summary(d: dict[str, Any]) -> str:
    """``json.dumps(d, allow_nan=False)``, the same text, fast for the flat dicts of numbers a
    summary is (the encoder's own path for anything else, and its ValueError for NaN)."""
    parts = []
    for k, v in d.items():
        kt = _KEY_TEXT.get(k)
        if kt is None:
            if k.__class__ is not str or len(_KEY_TEXT) > 4096:
                return _ENCODE(d)
            kt = _KEY_TEXT[k] = _ENCODE(k) + ": "
        c = v.__class__
        if c is float and v - v == 0.0:
            parts.append(kt + float.__repr__(v))
        elif v is None:
            parts.append(kt + "null")
        elif c is int:
            parts.append(kt + int.__repr__(v))
        elif c is bool:
            parts.append(kt + ("true" if v else "false"))
        else:
            return _ENCODE(d)
    return "{" + ", ".join(parts) + "}"


def _values(
    case_id: int,
    study_id: int,
    result: Any,
    compute_s: float,
    compute_cpu_s: float | None,
    version: str,
    summary_out: Callable[[dict[str, Any]], Any],
    stamp: Any,
) -> tuple[Any, ...]:
    """The column values of a result row, in :data:`RESULT_COLUMNS` order (the JSON summary
    holds only what has no column: see :func:`full_summary`)."""
    args = (case_id, study_id, result, compute_s, compute_cpu_s, version, summary_out, stamp)
    fast = _fast_values(*args)
    return fast if fast is not None else _generic_values(*args)


def _generic_values(
    case_id: int,
    study_id: int,
    result: Any,
    compute_s: float,
    compute_cpu_s: float | None,
    version: str,
    summary_out: Callable[[dict[str, Any]], Any],
    stamp: Any,
) -> tuple[Any, ...]:
    """:func:`_values` of any solver result, through its ``summary()``; the column values as
    the column types (plain float and int: PostgreSQL's binary ``COPY`` takes nothing else)."""
    summary, status, unloaded = _outcome(result)

    def f(key: str) -> float | None:
        v = summary.get(key)
        return None if v is None else float(v)

    def i(key: str) -> int | None:
        v = summary.get(key)
        if v is None:
            return None
        n = int(v)
        if n != v:
            raise ValueError(f"result: {key} = {v!r} is not a whole number")
        return n

    return (
        int(case_id), int(study_id), status, unloaded, f("max_disp_m") or 0.0,
        f("residual_disp_m"), f("max_abs_acc_m_s2"), f("max_force_N"), f("max_flange_force_N"),
        f("max_creep_force_N"), f("min_wheel_load_ratio"), i("n_steps"), f("dt"),
        i("newton_iterations"), compute_s, compute_cpu_s, version, summary_out(_extras(summary)),
        stamp,
    )  # fmt: skip


def result_row(
    case_id: int,
    study_id: int,
    result: Any,
    compute_s: float,
    compute_cpu_s: float | None = None,
    version: str | None = None,
    now: Any = None,
) -> dict[str, Any]:
    """The ``results`` row of a solver result, keyed by column name (for :func:`upsert_results`).

    Times in s; ``version`` and ``now`` default to :func:`railquake_version` and the current
    time. Non-finite floats become None (NULL).
    """
    vals = _values(
        case_id, study_id, result, compute_s, compute_cpu_s, version or railquake_version(),
        lambda d: d, now or utcnow(),
    )  # fmt: skip
    return dict(zip(RESULT_COLUMNS, vals, strict=True))


def _fast_dialect(session_or_dialect: Any) -> str | None:
    name = getattr(session_or_dialect, "name", None)
    return name if name in ("sqlite", "postgresql") else None


def _insert_sql(dialect_name: str) -> str:
    ph = "?" if dialect_name == "sqlite" else "%s"
    return (
        f"INSERT INTO results ({', '.join(RESULT_COLUMNS)}) "
        f"VALUES ({', '.join([ph] * len(RESULT_COLUMNS))}) ON CONFLICT (case_id) DO NOTHING"
    )


#: the session-local staging table of :func:`_copy_insert` (PostgreSQL), emptied at each commit
_STAGE = "railquake_results_stage"
_STAGE_DDL = (
    f"CREATE TEMPORARY TABLE IF NOT EXISTS {_STAGE} "
    "(LIKE results INCLUDING DEFAULTS) ON COMMIT DELETE ROWS"
)


def _insert_values(session: Session, params: list[tuple[Any, ...]]) -> int:
    """Run the driver-level insert of prepared tuples (summary as JSON text, timestamp in the
    driver's form); return the rows really inserted.

    SQLite: executemany of ``INSERT ... ON CONFLICT (case_id) DO NOTHING`` (the driver sums the
    rowcount). PostgreSQL: :func:`_copy_insert` (``COPY``), which costs about a third of
    psycopg's executemany per row (one statement for the batch instead of one per row).
    """
    conn = session.connection()
    if conn.dialect.name == "postgresql":
        return _copy_insert(session, params)
    res = conn.exec_driver_sql(_insert_sql(conn.dialect.name), params)
    return int(res.rowcount)


@cache
def _copy_types() -> tuple[str, ...]:
    """The types psycopg dumps :data:`RESULT_COLUMNS` as in the binary ``COPY``: the PostgreSQL
    column types of the model (``int4``, ``float8``, ...; the migrations create the same, see
    test_migrations_match_the_models), but ``text`` for the JSON summary, which is JSON text
    already (the server parses it; psycopg's ``json`` dumper would encode the str once more)."""
    from sqlalchemy.dialects import postgresql

    table = cast(Table, ResultRow.__table__)
    pg = postgresql.dialect()
    names = (table.c[c].type.compile(dialect=pg).split("(")[0].lower() for c in RESULT_COLUMNS)
    return tuple("text" if n == "json" else n for n in names)


def _copy_insert(session: Session, params: list[tuple[Any, ...]]) -> int:
    """PostgreSQL (psycopg 3): binary ``COPY`` of the tuples into ``results`` inside a savepoint
    (binary: a tenth of the text format's client CPU per row, 0.7 against 7.2 us, and 15 % less
    server CPU; the values go as the column types, so ints must be ints). A case
    that already has a result (the same batch running twice at once: a redelivery) makes the
    ``COPY`` fail with a unique violation; the savepoint is then rolled back and the tuples go
    through a temporary staging table and one ``INSERT ... SELECT ... ON CONFLICT (case_id) DO
    NOTHING``, which stores only the missing ones (idempotent as the plain insert)."""
    import psycopg
    from psycopg import errors
    from sqlalchemy.exc import DBAPIError, StatementError

    cols = ", ".join(RESULT_COLUMNS)
    dbapi: Any = session.connection().connection.driver_connection  # the psycopg Connection

    def copy_into(cur: Any, table: str) -> None:
        with cur.copy(f"COPY {table} ({cols}) FROM STDIN (FORMAT BINARY)") as copy:
            copy.set_types(_copy_types())
            write = copy.write_row
            for p in params:
                write(p)

    try:
        with dbapi.cursor() as cur:
            cur.execute("SAVEPOINT railquake_copy")
            try:
                copy_into(cur, "results")
            except errors.UniqueViolation:
                cur.execute("ROLLBACK TO SAVEPOINT railquake_copy")
                cur.execute("RELEASE SAVEPOINT railquake_copy")
            else:
                cur.execute("RELEASE SAVEPOINT railquake_copy")
                return len(params)
            cur.execute(_STAGE_DDL)
            copy_into(cur, _STAGE)
            cur.execute(
                f"INSERT INTO results ({cols}) SELECT {cols} FROM {_STAGE} "
                "ON CONFLICT (case_id) DO NOTHING"
            )
            n = int(cur.rowcount)
            cur.execute(f"TRUNCATE {_STAGE}")  # the next call in this transaction starts empty
            return n
    except (TypeError, ValueError, OverflowError) as exc:
        # a value psycopg cannot send as its column's type (a float for an int4, a naive
        # datetime for a timestamptz): as SQLAlchemy reports a bad parameter
        raise StatementError(
            f"a result value does not fit its column's type: {exc}", "COPY results", None, exc
        ) from exc
    except psycopg.Error as exc:
        # as SQLAlchemy's own statements raise them (OperationalError: a transient error the
        # callers retry; IntegrityError, ...), not the driver's exceptions
        raise DBAPIError.instance(
            "COPY results", None, exc, psycopg.Error, dialect=session.get_bind().dialect
        ) from exc


def _stamp(dialect: Any, t: Any) -> Any:
    col_type = ResultRow.__table__.c.created_at.type
    to_db = col_type.dialect_impl(dialect).bind_processor(dialect)
    return to_db(t) if to_db else t


def upsert_results(session: Session, rows: list[dict[str, Any]]) -> int:
    """Insert result rows (from :func:`result_row`), doing nothing for a case that already has
    one, and add the rows written to their studies' ``n_results``; return the number written.

    On SQLite and PostgreSQL the rows go through :func:`store_values` (prepared tuples, the
    summary serialised once here), which costs less than half of SQLAlchemy's per-row parameter
    processing.
    """
    by_study: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_study.setdefault(int(r["study_id"]), []).append(r)
    dialect = session.connection().dialect
    written = 0
    for study_id, group in by_study.items():
        if _fast_dialect(dialect) is None:
            n = _generic_insert(session, group)
            if n:
                add_results(session, study_id, n)
        else:
            plain = RESULT_COLUMNS[:-2]
            stamps: dict[Any, Any] = {}
            params = []
            for r in group:
                t = r["created_at"]
                if t not in stamps:
                    stamps[t] = _stamp(dialect, t)
                summary = dumps_summary(r["summary"])
                params.append(tuple([r[c] for c in plain]) + (summary, stamps[t]))
            n = store_values(session, study_id, params)
        written += n
    return written


def _generic_insert(session: Session, rows: list[dict[str, Any]]) -> int:
    """Insert the rows whose case has no result yet, through SQLAlchemy (other databases)."""
    existing = set(
        session.scalars(
            select(ResultRow.case_id).where(ResultRow.case_id.in_([r["case_id"] for r in rows]))
        )
    )
    fresh = [r for r in rows if r["case_id"] not in existing]
    if fresh:
        # a declarative class's __table__ is a Table (typed as FromClause by SQLAlchemy)
        session.execute(cast(Table, ResultRow.__table__).insert(), fresh)
    return len(fresh)


def store_values(session: Session, study_id: int, params: list[tuple[Any, ...]]) -> int:
    """Insert the prepared result tuples of study ``study_id`` (:func:`_insert_values`) and add
    the rows written to its ``n_results``, in the caller's transaction; return the rows written.
    """
    n = _insert_values(session, params) if params else 0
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


def _forget_start(factory: Callable[[], Session], study_id: int, batch: int) -> None:
    """Take back the start of a batch that ended in a Python exception (a failing case, a
    transient database error: retried, not a dead process). Best effort: with the database
    down this fails too, and the start stays counted."""
    try:
        with factory() as s, s.begin():
            s.execute(
                update(BatchStart)
                .where(
                    BatchStart.study_id == study_id,
                    BatchStart.batch == batch,
                    BatchStart.starts > 0,
                )
                .values(starts=BatchStart.starts - 1)
                .execution_options(synchronize_session=False)
            )
    except Exception:
        pass


def count_start(session: Session, study_id: int, batch: int) -> int:
    """Count one more start of ``batch`` (in the caller's transaction); return the starts
    without a finish so far, this one included (see service.models.BatchStart)."""
    name = session.get_bind().dialect.name
    now = utcnow()
    if name in ("postgresql", "sqlite"):
        from sqlalchemy.dialects import postgresql, sqlite

        dialect_insert: Any = postgresql.insert if name == "postgresql" else sqlite.insert
        upsert = (
            dialect_insert(BatchStart)
            .values(study_id=study_id, batch=batch, starts=1, last_started_at=now)
            .on_conflict_do_update(
                index_elements=["study_id", "batch"],
                set_={"starts": BatchStart.starts + 1, "last_started_at": now},
            )
            .returning(BatchStart.starts)
        )
        return int(session.execute(upsert).scalar_one())
    row = session.get(BatchStart, (study_id, batch), with_for_update=True)
    if row is None:
        session.add(BatchStart(study_id=study_id, batch=batch, starts=1, last_started_at=now))
        session.flush()
        return 1
    row.starts += 1
    row.last_started_at = now
    session.flush()
    return int(row.starts)


def fail_study(session_factory: Callable[[], Session], study_id: int, message: str) -> None:
    """Mark a queued or running study failed with ``message`` (its own transaction)."""
    with session_factory() as s, s.begin():
        s.execute(
            update(Study)
            .where(Study.id == study_id, Study.status.in_(("queued", "running")))
            .values(status="failed", error=message[:4000], finished_at=utcnow())
        )


#: a batch number no case has (batches are numbered from 0)
NO_BATCH = -1


def prepare_batches(
    study_id: int, db_url: str | None = None, expected_hash: str | None = None
) -> None:
    """Run :func:`run_batch` on a batch without cases (:data:`NO_BATCH`) in this process: the
    study is loaded and checked and a queued study marked running, nothing is computed, and the
    batch's statements are compiled into the engine's cache, which processes forked afterwards
    inherit (the local executor calls it before forking its pool)."""
    run_batch(study_id, NO_BATCH, db_url, expected_hash)


def run_batch(
    study_id: int,
    batch: int,
    db_url: str | None = None,
    expected_hash: str | None = None,
) -> BatchReport:
    """Compute the cases of ``batch`` of study ``study_id`` that have no result yet, and store them.

    ``db_url``: the database (default: the settings'); ``expected_hash``: the definition hash the
    batch was dispatched with (refused if the stored study differs). Raises
    :class:`StudyNotFound` / :class:`VersionMismatch` (permanent), sqlalchemy's OperationalError
    (transient: retry), or :class:`BatchError` when a case fails (the study is marked failed).
    """
    from service.db import session_factory

    t_wall, t_cpu = time.perf_counter(), time.process_time()
    factory = session_factory(db_url)
    report = BatchReport(study_id, batch)
    mismatch = crashed = ""
    with factory() as s, s.begin():
        study = s.get(Study, study_id)
        if study is None:
            raise StudyNotFound(f"study {study_id}: not found in this worker's database")
        if expected_hash is not None and study.definition_hash != expected_hash:
            raise VersionMismatch(
                f"study {study_id}: its definition hash {study.definition_hash[:12]} differs from "
                f"the dispatched {expected_hash[:12]}; refusing to mix results"
            )
        if study.status in ("cancelled", "failed", "done"):
            report.skipped = study.status
            report.wall_s = time.perf_counter() - t_wall
            return report
        version = railquake_version()
        if study.railquake_version != version:
            msg = (
                f"study {study_id} was created by railquake {study.railquake_version}; this worker "
                f"runs {version}; refusing to mix results across versions"
            )
            s.execute(
                update(Study)
                .where(Study.id == study_id)
                .values(status="failed", error=msg, finished_at=utcnow())
                .execution_options(synchronize_session=False)
            )
            mismatch = msg
        elif batch != NO_BATCH:
            # committed before anything else is loaded or computed: a start whose process dies
            # stays counted (a Python exception later takes it back, see below)
            starts = count_start(s, study_id, batch)
            limit = get_settings().max_batch_starts
            if starts > limit:
                crashed = (
                    f"batch {batch} was started {starts - 1} times without finishing: it kills "
                    "the process that runs it (out of memory? a crash in native code?); the "
                    f"results stored so far are kept ({study.n_results} of {study.n_cases}); "
                    f"RAILQUAKE_MAX_BATCH_STARTS={limit}"
                )
                s.execute(
                    update(Study)
                    .where(Study.id == study_id, Study.status.in_(("queued", "running")))
                    .values(status="failed", error=crashed, finished_at=utcnow())
                    .execution_options(synchronize_session=False)
                )
    if mismatch:  # raised after the block, so that the failed status is committed
        raise VersionMismatch(mismatch)
    if crashed:
        raise BatchError(f"study {study_id}: {crashed}")
    try:
        return _run_started(factory, study_id, batch, report, t_wall, t_cpu)
    except BaseException:
        if batch != NO_BATCH:  # not a dead process: this start does not count
            _forget_start(factory, study_id, batch)
        raise


def _run_started(
    factory: Any, study_id: int, batch: int, report: BatchReport, t_wall: float, t_cpu: float
) -> BatchReport:
    """The rest of :func:`run_batch` once the batch's start is counted: load its cases, compute
    them, store the results, the counter and the start's end in one transaction."""
    with factory() as s, s.begin():
        study = s.get(Study, study_id)
        assert study is not None
        defn = StudyDefinition.model_validate(study.definition)
        has_result = select(ResultRow.case_id).where(ResultRow.case_id == Case.id).exists()
        # Core execution (no ORM row loading): plain tuples of the case columns
        rows = (
            s.connection()
            .execute(
                select(
                    Case.id,
                    Case.model,
                    Case.T_eq,
                    Case.w_s,
                    Case.wave,
                    Case.amplitude_gal,
                    Case.period_s,
                )
                .where(Case.study_id == study_id, Case.batch == batch, ~has_result)
                # the insertion order, idx order in practice: the (study_id, batch) index gives
                # the rows in it without a sort on SQLite
                .order_by(Case.id)
            )
            .all()
        )
        record_ids = sorted(
            {int(r.wave.removeprefix("record:")) for r in rows if r.wave.startswith("record:")}
        )
        records: dict[int, Any] = {}
        if record_ids:
            for m in s.scalars(select(MotionRow).where(MotionRow.id.in_(record_ids))):
                records[m.id] = motion_from_row(m)
        if study.status == "queued":
            s.execute(
                update(Study)
                .where(Study.id == study_id, Study.status == "queued")
                .values(status="running", started_at=func.coalesce(Study.started_at, utcnow()))
                .execution_options(synchronize_session=False)
            )
    report.n_cases = len(rows)

    def _record(mid: int) -> Any:
        if mid not in records:
            raise ValueError(f"record:{mid}: the stored motion is missing")
        return records[mid]

    version, now = railquake_version(), utcnow()
    dialect = factory.kw["bind"].dialect
    fast = _fast_dialect(dialect) is not None
    if fast:  # prepared tuples for the driver-level insert
        stamp = _stamp(dialect, now)
    out: list[Any] = []
    append, wall, cpu = out.append, time.perf_counter, time.process_time
    solver_s = solver_cpu_s = 0.0
    for r in rows:
        c = CaseCoords._make(r[1:])
        t0, c0 = wall(), cpu()
        try:
            res = compute_case(defn, c, _record)
        except Exception as exc:
            msg = f"case {r[0]} {tuple(c)}: {type(exc).__name__}: {exc}"
            fail_study(factory, study_id, msg)
            raise BatchError(msg) from exc
        dt_case, cpu_case = wall() - t0, cpu() - c0
        solver_s += dt_case
        solver_cpu_s += cpu_case
        if fast:
            append(_values(r[0], study_id, res, dt_case, cpu_case, version, dumps_summary, stamp))
        else:
            append(result_row(r[0], study_id, res, dt_case, cpu_case, version, now))
    report.solver_s, report.solver_cpu_s = solver_s, solver_cpu_s
    report.n_computed = len(out)

    # the results, the study's result counter and (by the batch that completes it) the study's
    # status in one transaction: the counter is exact, and its row lock orders the batches
    with factory() as s, s.begin():
        if fast:
            report.n_written = store_values(s, study_id, out)
        else:
            report.n_written = upsert_results(s, out)
        if batch != NO_BATCH:  # finished: no longer a start without an end
            s.execute(
                delete(BatchStart)
                .where(BatchStart.study_id == study_id, BatchStart.batch == batch)
                .execution_options(synchronize_session=False)
            )
        # our own update, if we wrote, holds the row: this is the count after our batch
        n_done, n_total = s.execute(
            select(Study.n_results, Study.n_cases).where(Study.id == study_id)
        ).one()
        if n_done >= n_total:
            marked = s.execute(
                update(Study)
                .where(Study.id == study_id, Study.status.in_(("queued", "running")))
                .values(status="done", finished_at=utcnow())
            )
            report.study_done = bool(getattr(marked, "rowcount", 0))  # this batch completed it
    report.wall_s = time.perf_counter() - t_wall
    report.cpu_s = time.process_time() - t_cpu
    return report
