"""Pipeline benchmark: a fixed study of simplified cases through the local executor (1 and 2
processes, SQLite) and through Celery (2 worker processes, Redis, PostgreSQL).

The study is the sine part of the paper's Table 1 with the simplified model only: 6 T_eq × 9 w_s
× 80 periods × 3 amplitudes = 12,960 cases. For each run it prints

- cases per second (cases / wall time from the start of the run to the study being done;
  for the local executor this includes starting the process pool, for Celery the workers are
  started and warmed beforehand, as on a cluster);
- the share of wall time not spent in the solver: 1 - (sum of the per-case solver time stored
  with each result, ``results.compute_s``: motion construction + solver run) / (wall × processes);
- the 2-versus-1 scaling of the local executor (wall with 1 process / wall with 2), beside the
  machine's own bound: the throughput of the bare solver (no pipeline) in 2 independent
  processes against 1 (on a 2-vCPU machine whose vCPUs share a core or memory bandwidth this is
  below 2, and no pipeline can scale better).

Usage: ``.venv/bin/python bench/bench_pipeline.py [--no-celery | --only-celery]
[--amplitudes 200]`` (``--amplitudes`` runs a smaller study, 4,320 cases per amplitude, on a
busy machine). The CPU-time share (all CPU of the processes that run the study, parent
included) is the figure to compare on a shared machine; the wall-time share also measures the
other jobs.
Needs Redis at RAILQUAKE_BENCH_REDIS_URL (default redis://127.0.0.1:6379/14) and PostgreSQL at
RAILQUAKE_BENCH_PG_URL (default postgresql+psycopg://postgres@127.0.0.1:5432/postgres) for the
Celery run; it creates and drops its own database and queue.
"""

from __future__ import annotations

import argparse
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

STUDY: dict[str, Any] = {
    "name": "bench-table1-sine-simplified",
    "models": ["simplified"],
    "structure": {"T_eq": [0.5, 1.0, 1.5, 2.0, 2.5, 3.0],
                  "w_s": [18, 35, 50, 100, 150, 200, 250, 300, 350]},
    "suites": {"sine": {"periods": {"start": 0.2, "stop": 8.0, "count": 80},
                        "amplitudes_gal": [50, 200, 1000]}},
}  # fmt: skip
WARM = {
    "name": "bench-warm-up",
    "structure": {"T_eq": [1.0], "w_s": [100]},
    "suites": {"sine": {"periods": [0.5, 1.0], "amplitudes_gal": [100]}},
}


def _cpu_children() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _cpu_self() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _proc_tree_cpu(pid: int) -> float:
    """CPU time (s) of process ``pid`` and its descendants, from /proc (Linux)."""
    tick = os.sysconf("SC_CLK_TCK")
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
            for t in Path(f"/proc/{p}/task").iterdir():
                kids = (t / "children").read_text().split()
                todo += [int(k) for k in kids]
        except (OSError, ValueError, IndexError):
            continue
    return total


def _measure(url: str, sid: int, wall: float, procs: int, cpu: float) -> dict[str, float]:
    from sqlalchemy import func, select

    from service import db
    from service.models import Case, ResultRow, Study

    with db.session_factory(url)() as s:
        st = s.get(Study, sid)
        n, solver_s, solver_cpu = s.execute(
            select(
                func.count(), func.sum(ResultRow.compute_s), func.sum(ResultRow.compute_cpu_s)
            ).where(ResultRow.study_id == sid)
        ).one()
        assert st.status == "done" and n == st.n_cases, (st.status, n, st.n_cases)
        per_batch = sorted(
            float(v)
            for v in s.scalars(
                select(func.sum(ResultRow.compute_cpu_s))
                .join(Case, Case.id == ResultRow.case_id)
                .where(ResultRow.study_id == sid)
                .group_by(Case.batch)
            )
        )
    return {
        "batch_min": per_batch[0],
        "batch_median": per_batch[len(per_batch) // 2],
        "batch_max": per_batch[-1],
        "cases": n,
        "batches": st.n_batches,
        "wall_s": wall,
        "cases_per_s": n / wall,
        "solver_s": float(solver_s),
        "non_solver_share": 1.0 - float(solver_s) / (wall * procs),
        "cpu_s": cpu,
        "solver_cpu_s": float(solver_cpu),
        "non_solver_cpu_share": 1.0 - float(solver_cpu) / cpu,
    }


def run_local(workers: int, tmp: Path) -> dict[str, float]:
    """The study through the local executor with ``workers`` processes on a fresh SQLite."""
    from service import db, execution
    from service.study_schema import parse_definition

    url = f"sqlite:///{tmp / f'local{workers}.db'}"
    with db.session_factory(url)() as s:
        study = execution.create_study(s, "bench", parse_definition(STUDY), workers_hint=workers)
        sid = study.id
    t0, c0 = time.perf_counter(), _cpu_children() + _cpu_self()
    rep = execution.run_local(sid, workers=workers, db_url=url)
    wall, cpu = time.perf_counter() - t0, _cpu_children() + _cpu_self() - c0
    assert rep.status == "done"
    return _measure(url, sid, wall, workers, cpu)


def _wait_done(url: str, sid: int, timeout: float) -> None:
    from service import db
    from service.models import Study

    t0 = time.perf_counter()
    while True:
        with db.session_factory(url)() as s:
            st = s.get(Study, sid)
            if st.status in ("done", "failed", "cancelled"):
                assert st.status == "done", (st.status, st.error)
                return
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError(f"study {sid} not done after {timeout} s")
        time.sleep(0.05)


def run_celery(workers: int, tmp: Path) -> dict[str, float]:
    """The study through Celery: ``workers`` worker processes (one ``railquake worker -c N``)."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    from service import db, execution
    from service.models import Study
    from service.study_schema import parse_definition

    admin_url = os.environ.get(
        "RAILQUAKE_BENCH_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
    )
    broker = os.environ.get("RAILQUAKE_BENCH_REDIS_URL", "redis://127.0.0.1:6379/14")
    name = f"railquake_bench_{secrets.token_hex(4)}"
    queue = f"railquake-bench-{secrets.token_hex(4)}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    url = make_url(admin_url).set(database=name).render_as_string(hide_password=False)
    env = dict(os.environ)
    env.update(RAILQUAKE_DATABASE_URL=url, RAILQUAKE_BROKER_URL=broker,
               RAILQUAKE_CELERY_QUEUE=queue, RAILQUAKE_DATA_DIR=str(tmp / "celery"))  # fmt: skip
    os.environ.update(RAILQUAKE_CELERY_QUEUE=queue)
    from service.settings import reset_settings

    reset_settings()
    db.upgrade(url)
    log = (tmp / "worker.log").open("ab")
    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli", "worker", "-c", str(workers), "--loglevel", "ERROR"],
        cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    try:
        # warm-up: both pool processes load the solver kernels before the timed study
        with db.session_factory(url)() as s:
            warm = execution.create_study(s, "bench", parse_definition(WARM))
            execution.dispatch_celery(s, warm, broker)
        _wait_done(url, warm.id, 120)
        with db.session_factory(url)() as s:
            study = execution.create_study(
                s, "bench", parse_definition(STUDY), workers_hint=workers
            )
            sid = study.id
        t0, c0 = time.perf_counter(), _proc_tree_cpu(proc.pid)
        with db.session_factory(url)() as s:
            execution.dispatch_celery(s, s.get(Study, sid), broker)
        _wait_done(url, sid, 1800)
        wall, cpu = time.perf_counter() - t0, _proc_tree_cpu(proc.pid) - c0
        return _measure(url, sid, wall, workers, cpu)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        db.dispose_engines()
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def _line(label: str, m: dict[str, float]) -> str:
    return (
        f"{label:<27} {m['cases']} cases {m['batches']:>3} batches | wall {m['wall_s']:6.2f} s "
        f"{m['cases_per_s']:6.0f} cases/s, solver {m['solver_s']:6.2f} s, not in solver "
        f"{100 * m['non_solver_share']:5.1f} % of wall x procs | CPU {m['cpu_s']:6.2f} s, "
        f"solver {m['solver_cpu_s']:6.2f} s, not in solver {100 * m['non_solver_cpu_share']:4.1f} %"
        f" | batch solver CPU min/median/max {m['batch_min']:.2f}/{m['batch_median']:.2f}/"
        f"{m['batch_max']:.2f} s"
    )


def _solver_loop(repeats: int) -> float:
    """Wall time (s) of ``repeats`` passes of the bare solver over 80 sines (no pipeline)."""
    import solver

    motions = solver.sine_suite(amplitudes_gal=(200.0,))
    structure = solver.Structure(1.0, 100.0)
    t0 = time.perf_counter()
    for _ in range(repeats):
        for m in motions:
            solver.run_simplified(structure, m)
    return time.perf_counter() - t0


def solver_only_scaling(repeats: int = 40) -> float:
    """Throughput of the bare solver in 2 concurrent processes over 1 (the machine's bound)."""
    import multiprocessing

    _solver_loop(1)  # compiled/loaded before forking
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        one = pool.apply(_solver_loop, (repeats,))
    with ctx.Pool(2) as pool:
        walls = pool.map(_solver_loop, [repeats, repeats])
    return 2.0 * one / max(walls)


def main() -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-celery", action="store_true", help="skip the Celery run")
    ap.add_argument("--only-celery", action="store_true", help="only the Celery run")
    ap.add_argument(
        "--amplitudes",
        type=float,
        nargs="+",
        default=None,
        help="sine amplitudes (gal) of the study (default the paper's 50 200 1000)",
    )
    args = ap.parse_args()
    if args.amplitudes:
        STUDY["suites"]["sine"]["amplitudes_gal"] = args.amplitudes
    os.environ.setdefault("RAILQUAKE_CODE_FINGERPRINT", "false")  # shared, edited source tree
    with tempfile.TemporaryDirectory(prefix="railquake-bench-") as d:
        tmp = Path(d)
        os.environ["RAILQUAKE_DATA_DIR"] = str(tmp / "data")
        from service.settings import get_settings

        st = get_settings()
        from worker.local import warm_up

        warm_up({"simplified"})  # the kernels are loaded before timing (a warm node)
        print(f"railquake pipeline benchmark: Table 1 sine suite, simplified model; "
              f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; batch target "
              f"{st.batch_target_seconds} s")  # fmt: skip
        if not args.only_celery:
            one = run_local(1, tmp)
            print(_line("local, 1 process", one), flush=True)
            two = run_local(2, tmp)
            print(_line("local, 2 processes", two), flush=True)
            print(f"local scaling 2 vs 1 processes: {one['wall_s'] / two['wall_s']:.2f}x")
            print(
                f"bare solver, 2 independent processes vs 1: {solver_only_scaling():.2f}x "
                "(the machine's bound on any 2-process scaling)"
            )
        if not args.no_celery:
            cel = run_celery(2, tmp)
            print(_line("celery, 2 worker processes", cel), flush=True)
        print(f"load average at the end {os.getloadavg()[0]:.2f} (a shared machine: timings noisy)")


if __name__ == "__main__":
    main()
