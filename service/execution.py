"""Submitting, running and cancelling studies (shared by the CLI and the API).

- :func:`create_study` validates what the schema cannot (models and suites available in this
  solver, records owned by the caller, the case bound), then stores the Study and its Case rows
  with their batch numbers (service.expansion's cost model) and commits.
- :func:`dispatch_celery` sends one Celery task per pending batch (broker: the argument or
  ``RAILQUAKE_BROKER_URL``); :func:`run_local` runs the batches in a local process pool.
  :func:`submit_study` is create + dispatch when a broker is configured.
- :func:`cancel_study` marks the study cancelled: pending batches then do nothing when a worker
  takes them, the local executor drops them, and the batches already running finish.
- :func:`recompute_case` reruns one stored case (e.g. with ``record=True`` for time histories).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from sqlalchemy import delete, insert, select, update
from sqlalchemy.orm import Session

from service import expansion
from service.models import BatchStart, Case, MotionRow, ResultRow, Study, utcnow
from service.settings import get_settings, railquake_version
from service.study_schema import StudyDefinition

Owned = TypeVar("Owned", Study, MotionRow)


class NotFound(LookupError):
    """No such study/case/motion for this owner (the API answers 404)."""


class NotRunnable(ValueError):
    """The study asks for something this installation cannot run (the API answers 422)."""


def check_runnable(session: Session, owner: str, defn: StudyDefinition) -> None:
    """Raise :class:`NotRunnable` when a model, suite or record of ``defn`` is unavailable."""
    from worker import batch

    if "detailed" in defn.models:
        try:
            batch.run_detailed_fn()
            batch.vehicle_for(defn)
        except (RuntimeError, ValueError, TypeError) as exc:
            raise NotRunnable(f"models: detailed: {exc}") from None
    if defn.suites.design is not None:
        try:
            from solver import design_motions

            for name in defn.suites.design.names():
                design_motions.target(name)
        except ImportError:
            raise NotRunnable(
                "suites.design: the design-motion suite is not available in this version"
            ) from None
        except (ValueError, KeyError) as exc:
            raise NotRunnable(f"suites.design: {exc}") from None
    if defn.suites.records is not None:
        ids = defn.suites.records.motion_ids
        found = set(
            session.scalars(
                select(MotionRow.id).where(MotionRow.id.in_(ids), MotionRow.owner == owner)
            )
        )
        missing = [i for i in ids if i not in found]
        if missing:
            raise NotRunnable(
                "suites.records.motion_ids: no stored motion with id "
                + ", ".join(str(i) for i in missing)
            )


def create_study(
    session: Session,
    owner: str,
    defn: StudyDefinition,
    workers_hint: int = 2,
    executor: str | None = None,
) -> Study:
    """Store ``defn`` as a queued study with its cases and batches; commit; return the Study.

    Raises :class:`service.expansion.StudyTooLarge` over the case bound and
    :class:`NotRunnable` for an unavailable model, suite or record. ``workers_hint`` is the
    parallelism the batch sizing aims at (see service.expansion).
    """
    coords = expansion.expand(defn)
    check_runnable(session, owner, defn)
    record_info: dict[int, tuple[float, float]] = {}
    if defn.suites.records is not None:
        for mid, n, dt in session.execute(
            select(MotionRow.id, MotionRow.n, MotionRow.dt).where(
                MotionRow.id.in_(defn.suites.records.motion_ids)
            )
        ):
            record_info[mid] = ((n - 1) * dt, dt)
    st = get_settings()
    costs = [expansion.case_cost(defn, c, st, record_info) for c in coords]
    batches = expansion.make_batches(costs, workers=workers_hint, settings=st)
    study = Study(
        owner=owner,
        name=defn.name,
        definition=defn.resolved(),
        definition_hash=defn.hash(),
        railquake_version=railquake_version(),
        status="queued",
        n_cases=len(coords),
        n_batches=expansion.n_batches(batches),
        est_compute_s=expansion.total_cost(costs),
        executor=executor,
    )
    session.add(study)
    session.flush()
    insert_cases(session, study.id, coords, batches)
    session.commit()
    return study


def insert_cases(
    session: Session,
    study_id: int,
    coords: Sequence[expansion.CaseCoords],
    batches: Sequence[int],
) -> None:
    """Insert the cases of study ``study_id``: ``coords[i]`` as case ``idx`` i in batch
    ``batches[i]``, in chunks of 5000 rows (the caller commits)."""
    rows = [
        {
            "study_id": study_id,
            "idx": i,
            "batch": b,
            "model": c.model,
            "T_eq": c.T_eq,
            "w_s": c.w_s,
            "wave": c.wave,
            "amplitude_gal": c.amplitude_gal,
            "period_s": c.period_s,
        }
        for i, (c, b) in enumerate(zip(coords, batches, strict=True))
    ]
    chunk = 5000
    for k in range(0, len(rows), chunk):
        session.execute(insert(Case), rows[k : k + chunk])


def pending_batches(session: Session, study_id: int) -> list[int]:
    """Batch numbers of the study that still have cases without a result, ascending."""
    has_result = select(ResultRow.case_id).where(ResultRow.case_id == Case.id).exists()
    return list(
        session.scalars(
            select(Case.batch)
            .where(Case.study_id == study_id, ~has_result)
            .distinct()
            .order_by(Case.batch)
        )
    )


class StudyBusy(ValueError):
    """The study is queued or running: resuming it would run its pending batches twice."""


def requeue(session: Session, study: Study, interrupted: bool = False) -> bool:
    """Make a cancelled or failed study runnable again (the caller commits): queued, its error
    cleared and its batches' start counts forgotten (resuming is a decision to try again; the
    stored results are kept and only the missing cases will be computed). ``interrupted``: a
    queued or running study is taken for one whose executor died (a local run killed) and is
    requeued too. A study whose every case has a result (its last batches finished after a
    cancel) becomes done instead.

    The study is claimed with a conditional update: of two requeues at once (a double click on
    resume) one wins. Returns True when this call requeued it, False when the study was not in
    a resumable state (``study`` is then refreshed from the database).
    """
    resumable = ("cancelled", "failed") + (("queued", "running") if interrupted else ())
    if study.status not in resumable:
        return False
    session.flush()  # the caller's pending changes, before the study is re-read below
    finished = study.finished_at
    claimed = session.execute(
        update(Study)
        .where(Study.id == study.id, Study.status.in_(resumable))
        .values(status="queued", error=None, finished_at=None)
        .execution_options(synchronize_session=False)
    )
    session.refresh(study)
    if not getattr(claimed, "rowcount", 0):
        return False
    session.execute(delete(BatchStart).where(BatchStart.study_id == study.id))
    if study.n_results >= study.n_cases:
        study.status, study.finished_at = "done", finished or utcnow()
    return True


def dispatch_celery(
    session: Session, study: Study, broker_url: str | None = None, interrupted: bool = False
) -> int:
    """Send one Celery task per pending batch of ``study``; return the number sent.

    Raises RuntimeError when the broker is unreachable (checked first; a failure half-way marks
    the study failed).
    """
    from worker.celery_app import check_broker, get_app

    app = get_app(broker_url)
    check_broker(broker_url)
    batches = pending_batches(session, study.id)
    study.executor = "celery"
    requeue(session, study, interrupted)
    session.commit()
    queue = get_settings().celery_queue
    try:
        for b in batches:
            app.send_task(
                "railquake.run_batch", args=[study.id, b, study.definition_hash], queue=queue
            )
    except Exception as exc:
        msg = f"dispatch to the broker failed: {type(exc).__name__}: {exc}"
        study.status = "failed"
        study.error = msg
        session.commit()
        raise RuntimeError(msg) from None
    return len(batches)


def submit_study(
    session: Session,
    owner: str,
    defn: StudyDefinition,
    broker_url: str | None = None,
) -> Study:
    """Create the study and, when a broker is configured (argument or settings), dispatch it.

    Without a broker the study stays queued: run it with :func:`run_local` (the CLI) or
    :func:`start_local_background`. An unreachable broker raises RuntimeError before anything is
    stored.
    """
    url = broker_url or get_settings().broker_url
    if url:
        from worker.celery_app import check_broker

        check_broker(url)  # before storing a study nobody could run (RuntimeError)
    study = create_study(session, owner, defn, executor="celery" if url else "local")
    if url:
        dispatch_celery(session, study, url)
    return study


def resume_study(
    session: Session,
    owner: str,
    study_id: int,
    broker_url: str | None = None,
    db_url: str | None = None,
) -> Study:
    """Compute the missing cases of a cancelled or failed study ``study_id``: on Celery when a
    broker is configured (argument or settings), else in a local process pool in a background
    thread. A done study is left as it is; the stored results are kept. Raises
    :class:`NotFound`, :class:`StudyBusy` for a queued or running study (its batches would run
    twice and count starts twice), or RuntimeError when the broker is unreachable."""
    study = get_owned_study(session, owner, study_id)
    if study.status == "done":
        return study
    if study.status in ("queued", "running"):
        raise StudyBusy(
            f"study {study_id} is {study.status}: its batches are on their way; cancel it "
            "first to resume it"
        )
    url = broker_url or get_settings().broker_url
    if url:
        from worker.celery_app import check_broker

        check_broker(url)  # before the study is claimed (RuntimeError: 503, the study unchanged)
    if not requeue(session, study):
        session.rollback()
        raise StudyBusy(f"study {study_id} is {study.status}: it is being resumed already")
    session.commit()
    if study.status == "done":  # nothing missing: cancelled after its last batch
        return study
    if url:
        dispatch_celery(session, study, url)  # a failure half-way marks the study failed
    else:
        start_local_background(study.id, workers=get_settings().local_workers, db_url=db_url)
    return study


def run_local(
    study_id: int,
    workers: int | None = None,
    db_url: str | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    inline: bool = False,
    interrupted: bool = False,
) -> Any:
    """Run the pending batches of a study in a local process pool (worker.local.run_local)."""
    from worker.local import run_local as _run

    return _run(
        study_id,
        workers=workers,
        db_url=db_url,
        on_progress=on_progress,
        inline=inline,
        interrupted=interrupted,
    )


def start_local_background(
    study_id: int, workers: int | None = None, db_url: str | None = None
) -> threading.Thread:
    """Run :func:`run_local` in a daemon thread (a server without a broker); return the thread."""
    t = threading.Thread(
        target=run_local,
        args=(study_id,),
        kwargs={"workers": workers, "db_url": db_url},
        name=f"railquake-study-{study_id}",
        daemon=True,
    )
    t.start()
    return t


def get_owned(session: Session, model: type[Owned], row_id: int, owner: str, what: str) -> Owned:
    """The ``model`` row ``row_id`` of ``owner``, or :class:`NotFound` ("<what> <id>: not found")
    when it does not exist or belongs to another owner (the two answer alike)."""
    row = session.get(model, row_id)
    if row is None or row.owner != owner:
        raise NotFound(f"{what} {row_id}: not found")
    return row


def get_owned_study(session: Session, owner: str, study_id: int) -> Study:
    """The study ``study_id`` of ``owner``, or :class:`NotFound`."""
    return get_owned(session, Study, study_id, owner, "study")


def cancel_study(session: Session, owner: str, study_id: int) -> Study:
    """Cancel a queued or running study (pending batches will not run); commit; return it."""
    study = get_owned_study(session, owner, study_id)
    if study.status in ("queued", "running"):
        study.status = "cancelled"
        study.finished_at = utcnow()
        session.commit()
    return study


def delete_study(session: Session, owner: str, study_id: int) -> None:
    """Delete a study with its cases and results; commit.

    The study's row is locked first (``FOR UPDATE``; a no-op on SQLite, which locks the whole
    database): a batch storing results of the study is waited for, and one that comes after
    fails cleanly. Without it the deletion and a storing batch each held a lock the other
    wanted (batch_starts against the study row): a deadlock on PostgreSQL."""
    get_owned_study(session, owner, study_id)
    session.execute(select(Study.id).where(Study.id == study_id).with_for_update())
    session.execute(delete(BatchStart).where(BatchStart.study_id == study_id))
    session.execute(delete(ResultRow).where(ResultRow.study_id == study_id))
    session.execute(delete(Case).where(Case.study_id == study_id))
    session.execute(delete(Study).where(Study.id == study_id))
    session.commit()


def recompute_case(
    session: Session, owner: str, study_id: int, case_id: int, record: bool = True
) -> Any:
    """Rerun one case of a study from its stored definition (deterministic); return the Result."""
    from worker.batch import compute_case, motion_from_row

    study = get_owned_study(session, owner, study_id)
    case = session.get(Case, case_id)
    if case is None or case.study_id != study_id:
        raise NotFound(f"case {case_id}: not found in study {study_id}")
    defn = StudyDefinition.model_validate(study.definition)
    coords = expansion.CaseCoords(
        case.model, case.T_eq, case.w_s, case.wave, case.amplitude_gal, case.period_s
    )

    def records(mid: int) -> Any:
        row = session.get(MotionRow, mid)
        if row is None:
            raise NotFound(f"motion {mid}: not found")
        return motion_from_row(row)

    return compute_case(defn, coords, records, record=record)
