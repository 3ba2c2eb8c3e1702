"""The `railquake` command line: studies, workers, the database and motions.

Studies run locally (a process pool, SQLite by default) unless a broker is given (``--broker`` or
``RAILQUAKE_BROKER_URL``), in which case their batches go to Celery workers (``railquake worker``).
Bad input gives a one-line ``error: ...`` on stderr and exit status 1 (2 for usage errors).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from service import cli_api, cli_motions

app = typer.Typer(
    help="railquake: seismic train-structure interaction studies.", no_args_is_help=True
)
app.add_typer(cli_motions.app, name="motions")
cli_api.register(app)

study_app = typer.Typer(help="Run and inspect parametric studies.", no_args_is_help=True)
db_app = typer.Typer(help="The database (SQLite by default, RAILQUAKE_DATABASE_URL).")
app.add_typer(study_app, name="study")
app.add_typer(db_app, name="db")

F = TypeVar("F", bound=Callable[..., Any])


def _one_line(exc: BaseException) -> str:
    msg = str(exc).strip().splitlines()
    return msg[0] if msg else type(exc).__name__


def friendly(fn: F) -> F:
    """Turn the expected failures of a command into ``error: <one line>`` and exit status 1."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from sqlalchemy.exc import SQLAlchemyError

        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort):
            raise
        except (ValueError, LookupError, OSError, RuntimeError) as exc:
            typer.echo(f"error: {_one_line(exc)}", err=True)
            raise typer.Exit(1) from None
        except SQLAlchemyError as exc:
            typer.echo(f"error: database: {_one_line(exc.orig or exc)}", err=True)  # type: ignore[attr-defined]
            raise typer.Exit(1) from None

    return wrapper  # type: ignore[return-value]


def _owner() -> str:
    from service.settings import get_settings

    return get_settings().local_owner


def _session():  # type: ignore[no-untyped-def]
    from service.db import session_factory

    return session_factory()()


@app.command()
def version() -> None:
    """Print the railquake version."""
    from importlib.metadata import version as _v

    typer.echo(_v("railquake"))


# ----------------------------------------------------------------------------- db
@db_app.command("upgrade")
@friendly
def db_upgrade(
    url: str | None = typer.Option(None, help="database URL (default: RAILQUAKE_DATABASE_URL)"),
) -> None:
    """Apply the database migrations (Alembic) up to the newest."""
    from service import db

    rev = db.upgrade(url)
    typer.echo(f"database {db.database_url(url)} at revision {rev}")


# ----------------------------------------------------------------------------- worker
@app.command()
@friendly
def worker(
    concurrency: int = typer.Option(0, "--concurrency", "-c", help="processes (0: cores)"),
    broker: str | None = typer.Option(None, help="broker URL (default: RAILQUAKE_BROKER_URL)"),
    loglevel: str = typer.Option("INFO", help="Celery log level"),
    pool: str = typer.Option("prefork", help="Celery pool: prefork or solo"),
) -> None:
    """Start a Celery worker that runs study batches (needs a broker and a shared database)."""
    import os

    from service import db
    from service.settings import get_settings
    from worker.celery_app import get_app

    st = get_settings()
    url = broker or st.broker_url
    if not url:
        raise ValueError("no broker: give --broker URL or set RAILQUAKE_BROKER_URL")
    db.get_engine()  # migrate (or fail) before taking tasks
    from worker.local import warm_up

    warm_up({"simplified", "detailed"})  # load the numba kernels once, before the pool forks
    argv = ["worker", "-Q", st.celery_queue, "--loglevel", loglevel, "--pool", pool]
    argv += ["--concurrency", str(concurrency or os.cpu_count() or 1), "--without-gossip"]
    argv += ["--without-mingle", "--without-heartbeat"]
    get_app(url).worker_main(argv=argv)


# ----------------------------------------------------------------------------- study
def _progress_bar():  # type: ignore[no-untyped-def]
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("cases"),
        TaskProgressColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        transient=False,
    )


#: the options of the commands that run a study (``study run``, ``study resume``)
WorkersOption = Annotated[
    int | None, typer.Option("--workers", "-w", min=1, help="local processes")
]
BrokerOption = Annotated[str | None, typer.Option(help="send the batches to Celery at this broker")]
DetachOption = Annotated[bool, typer.Option(help="with a broker: submit and return at once")]


@study_app.command("run")
@friendly
def study_run(
    file: Path = typer.Argument(..., help="study file (.toml or .json)"),
    workers: WorkersOption = None,
    broker: BrokerOption = None,
    detach: DetachOption = False,
) -> None:
    """Run a study: locally in a process pool, or on Celery workers when a broker is set."""

    from service import execution
    from service.settings import get_settings
    from service.study_schema import load_definition

    st = get_settings()
    defn = load_definition(file)
    url = broker or st.broker_url
    n_workers = st.resolved_local_workers(workers)
    if url:
        from worker.celery_app import check_broker

        check_broker(url)  # before storing a study nobody could run
    with _session() as s:
        study = execution.create_study(
            s, _owner(), defn, workers_hint=n_workers, executor="celery" if url else "local"
        )
        sid, n = study.id, study.n_cases
        typer.echo(
            f"study {sid} '{defn.name}': {n} cases in {study.n_batches} batches "
            f"(~{study.est_compute_s:.0f} s of compute), definition {study.definition_hash[:12]}"
        )
        if url:
            execution.dispatch_celery(s, study, url)
            typer.echo(f"dispatched to Celery at {url} (queue {st.celery_queue})")
    _follow(sid, n, url, n_workers, detach)


def _follow(
    sid: int, n: int, url: str | None, n_workers: int, detach: bool, interrupted: bool = False
) -> None:
    """Run study ``sid`` locally (no broker) or follow it on Celery, with a progress bar; print
    its final state; exit 1 unless it is done."""
    from service import execution, queries

    if url and detach:
        typer.echo(f"follow it with: railquake study status {sid}")
        return
    t0 = time.perf_counter()
    failure = ""
    with _progress_bar() as bar:
        task = bar.add_task(f"study {sid}", total=n)
        if url:
            try:
                while True:
                    with _session() as s:  # one row a poll: no outcome counts until the end
                        info = queries.study_status(s, _owner(), sid, with_outcomes=False)
                    bar.update(task, completed=info.n_results)
                    if info.status in ("done", "failed", "cancelled"):
                        break
                    time.sleep(0.5)
            except KeyboardInterrupt:
                bar.stop()
                typer.echo(f"\nstudy {sid} goes on on the workers: railquake study status {sid}")
                raise typer.Exit(130) from None
        else:
            try:
                execution.run_local(
                    sid,
                    workers=n_workers,
                    on_progress=lambda k, _n: bar.update(task, completed=k),
                    interrupted=interrupted,
                )
            except KeyboardInterrupt:
                bar.stop()
                typer.echo(
                    f"\nstudy {sid} cancelled; its missing cases: railquake study resume {sid}"
                )
                raise typer.Exit(130) from None
            except RuntimeError as exc:  # a failed batch: the study records why, printed below
                failure = _one_line(exc)
    wall = time.perf_counter() - t0
    with _session() as s:
        info = queries.study_status(s, _owner(), sid)
    typer.echo(
        f"study {sid}: {info.status}, {info.n_results}/{info.n_cases} results in {wall:.1f} s "
        f"({info.n_results / max(wall, 1e-9):.0f} cases/s)"
    )
    if info.error or failure:
        typer.echo(f"error: {info.error or failure}", err=True)
    if info.status != "done":
        if info.status in ("failed", "cancelled"):
            typer.echo(f"the results stored are kept; the missing cases: "
                       f"railquake study resume {sid}", err=True)  # fmt: skip
        raise typer.Exit(1)
    typer.echo(f"tables: railquake study show {sid} [--correlation] [--ratios]")


@study_app.command("resume")
@friendly
def study_resume(
    study_id: int = typer.Argument(..., help="study id"),
    workers: WorkersOption = None,
    broker: BrokerOption = None,
    detach: DetachOption = False,
) -> None:
    """Compute the missing cases of a cancelled, failed or interrupted study (the results
    stored are kept; a done study has none)."""

    from service import execution, queries
    from service.settings import get_settings

    st = get_settings()
    url = broker or st.broker_url
    n_workers = st.resolved_local_workers(workers)
    with _session() as s:
        info = queries.study_status(s, _owner(), study_id)
        if info.status == "done":
            typer.echo(f"study {study_id} is done: {info.n_results}/{info.n_cases} results")
            return
        typer.echo(
            f"study {study_id} '{info.name}': {info.status}, "
            f"{info.n_cases - info.n_results} of {info.n_cases} cases missing"
        )
        interrupted = info.status in ("queued", "running")
        if interrupted:
            typer.echo(
                f"study {study_id} is {info.status}: taken for an interrupted run (if it is still "
                "running elsewhere, its pending batches run twice; harmless, results are stored "
                "once)",
                err=True,
            )
        if url:
            from worker.celery_app import check_broker

            check_broker(url)
            n_sent = execution.dispatch_celery(
                s, execution.get_owned_study(s, _owner(), study_id), url, interrupted
            )
            typer.echo(f"{n_sent} batches dispatched to Celery at {url} (queue {st.celery_queue})")
    _follow(study_id, info.n_cases, url, n_workers, detach, interrupted)


@study_app.command("status")
@friendly
def study_status(study_id: int = typer.Argument(..., help="study id")) -> None:
    """Status, progress, outcomes and timings of a study."""
    from service import queries
    from service.tables import print_status

    with _session() as s:
        info = queries.study_status(s, _owner(), study_id)
    print_status(info)


@study_app.command("list")
@friendly
def study_list(limit: int = typer.Option(20, min=1, max=1000)) -> None:
    """The newest studies."""
    from service import queries
    from service.tables import print_study_list

    with _session() as s:
        infos, total = queries.list_studies(s, _owner(), limit=limit)
    print_study_list(infos, total)


@study_app.command("show")
@friendly
def study_show(
    study_id: int = typer.Argument(..., help="study id"),
    correlation: bool = typer.Option(False, "--correlation", help="correlation grids"),
    ratios: bool = typer.Option(False, "--ratios", help="displacement-ratio grids"),
    model: str | None = typer.Option(None, help="spectra: only this model"),
    T_eq: float | None = typer.Option(None, "--T-eq", help="spectra: only this T_eq (s)"),
    w_s: float | None = typer.Option(None, "--w-s", help="spectra: only this w_s (kN/m)"),
    amplitude: float | None = typer.Option(None, help="only this sine amplitude (gal)"),
) -> None:
    """Tables of a study: response spectra (default), correlation grids, ratio grids."""
    from service import tables

    with _session() as s:
        tables.show(
            s, _owner(), study_id, correlation=correlation, ratios=ratios, model=model,
            T_eq=T_eq, w_s=w_s, amplitude=amplitude,
        )  # fmt: skip


@study_app.command("export")
@friendly
def study_export(
    study_id: int = typer.Argument(..., help="study id"),
    csv: Path = typer.Option(..., "--csv", help="directory for the CSV files"),
) -> None:
    """Export a study as CSV: cases, spectra, correlation and ratios."""
    from service import queries

    with _session() as s:
        files = queries.export_csv(s, _owner(), study_id, csv)
    for f in files:
        typer.echo(str(f))


@study_app.command("report")
@friendly
def study_report(
    study_id: int = typer.Argument(..., help="study id"),
    out: Path = typer.Option(..., "--out", help="directory for the PNG figures"),
) -> None:
    """PNG figures of a study (paper Figs. 6 and 8)."""
    from service.report import make_report

    with _session() as s:
        files = make_report(s, _owner(), study_id, out)
    for f in files:
        typer.echo(str(f))


@study_app.command("cancel")
@friendly
def study_cancel(study_id: int = typer.Argument(..., help="study id")) -> None:
    """Cancel a study: its pending batches will not run."""
    from service import execution

    with _session() as s:
        st = execution.cancel_study(s, _owner(), study_id)
    typer.echo(f"study {study_id}: {st.status}")


def main() -> None:
    """Entry point for ``python -m service.cli``."""
    app()


if __name__ == "__main__":
    main()
    sys.exit(0)
