"""Pipeline benchmark: a fixed study of simplified cases through the local executor (1 and 2
processes, SQLite) and through Celery (2 worker processes, Redis, PostgreSQL).

The study is the sine suite of the paper's Table 1 (80 periods 0.2-8 s × 50, 200, 1000 gal)
with the simplified model on a structure grid of 26 T_eq (0.5-3.0 s every 0.1 s) × the paper's
9 w_s: 56,160 cases, about 14 s of solver on one core. Its cases are the paper's own, the
cheapest a study has (0.2 ms each on average), so the per-case pipeline work weighs the most;
the grid is finer than the paper's 6 T_eq so that the run is long enough (7 s with 2 processes)
for the last round of batches to be a small part of it, as in a real study (the paper's Table 1
runs for 14 min). ``--grid paper`` runs the paper's 6 × 9 grid (12,960 cases, 1.6 s with 2
processes: there the tail of the last round, a fixed ~0.1-0.2 s on this shared machine, is 5-10 %
of the wall). For each run it prints

- cases per second (cases / wall time from the start of the run to the study being done;
  for the local executor this includes starting the process pool, for Celery the workers are
  started and warmed beforehand, as on a cluster, and the end is the study's ``finished_at``,
  stamped by the last batch);
- the share of wall time not spent in the solver: 1 - (sum of the per-case solver time stored
  with each result, ``results.compute_s``: motion construction + solver run) / (wall × processes);
  and the same on CPU time (all CPU of the processes that run the study, parent included; for
  Celery the PostgreSQL and Redis servers' CPU is printed beside it);
- the 2-versus-1 scaling of the local executor (wall with 1 process / wall with 2), beside the
  machine's own bound: the throughput of the bare solver (no pipeline) in 2 independent
  processes against 1 (on a 2-vCPU machine whose vCPUs share a core or memory bandwidth this is
  below 2, and no pipeline can scale better).

Each kind of run is repeated (``--repeats``, default 3; the local ones interleaved) and the
medians are printed last. Usage: ``.venv/bin/python bench/bench_pipeline.py [--no-celery |
--only-celery] [--grid fine|paper] [--amplitudes 200] [--repeats 3]`` (``--amplitudes`` runs a
smaller study, a third per amplitude left out). The wall-time shares measure the other jobs of a
shared machine too; the CPU-time shares are the figures to compare across runs.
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
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from statistics import median
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: the structure grids of ``--grid``: T_eq (s) and w_s (kN/m)
GRIDS: dict[str, dict[str, list[float]]] = {
    "fine": {"T_eq": [round(0.5 + 0.1 * i, 1) for i in range(26)],
             "w_s": [18, 35, 50, 100, 150, 200, 250, 300, 350]},
    "paper": {"T_eq": [0.5, 1.0, 1.5, 2.0, 2.5, 3.0],
              "w_s": [18, 35, 50, 100, 150, 200, 250, 300, 350]},
}  # fmt: skip
STUDY: dict[str, Any] = {
    "name": "bench-table1-sine-simplified",
    "models": ["simplified"],
    "structure": dict(GRIDS["fine"]),
    "suites": {"sine": {"periods": {"start": 0.2, "stop": 8.0, "count": 80},
                        "amplitudes_gal": [50, 200, 1000]}},
}  # fmt: skip
#: the Celery runs' databases (``--celery-db``) and their labels
CELERY_DB = {"postgresql": "+ PostgreSQL", "sqlite": "+ SQLite"}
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


def _stat(path: Path) -> tuple[str, float]:
    """(command name, user + system CPU time in s) of one /proc/<pid>/stat file (Linux)."""
    head, rest = path.read_text().rsplit(")", 1)
    fields = rest.split()
    return head.split("(", 1)[1], (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _proc_tree_cpu(pid: int) -> float:
    """CPU time (s) of process ``pid`` and its descendants, from /proc (Linux)."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            total += _stat(Path(f"/proc/{p}/stat"))[1]
            for t in Path(f"/proc/{p}/task").iterdir():
                kids = (t / "children").read_text().split()
                todo += [int(k) for k in kids]
        except (OSError, ValueError, IndexError):
            continue
    return total


def _measure(url: str, sid: int, wall: float, procs: int, cpu: float) -> dict[str, float]:
    from sqlalchemy import func, select

    from service.store import db
    from service.store.models import Case, ResultRow, Study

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


def run_local(workers: int, tmp: Path, rep: int = 0) -> dict[str, float]:
    """The study through the local executor with ``workers`` processes on a fresh SQLite."""
    from service.store import db, studies
    from service.study.schema import parse_definition
    from worker import local

    url = f"sqlite:///{tmp / f'local{workers}-{rep}.db'}"
    with db.session_factory(url)() as s:
        study = studies.create_study(s, "bench", parse_definition(STUDY), workers_hint=workers)
        sid = study.id
    t0, c0 = time.perf_counter(), _cpu_children() + _cpu_self()
    rep = local.run_local(sid, workers=workers, db_url=url)
    wall, cpu = time.perf_counter() - t0, _cpu_children() + _cpu_self() - c0
    assert rep.status == "done"
    return _measure(url, sid, wall, workers, cpu)


def _wait_done(url: str, sid: int, timeout: float) -> None:
    from service.store import db
    from service.store.models import Study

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


@contextmanager
def celery_worker(
    workers: int, tmp: Path, database: str = "postgresql"
) -> Iterator[tuple[str, str, int]]:
    """A fresh database (``database``: a PostgreSQL database, or a SQLite file) and one
    ``railquake worker -c workers`` on a fresh Redis queue, warmed up; yields (database URL,
    broker URL, worker pid); drops both afterwards."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    from service.store import db, studies
    from service.store.models import Study
    from service.study.schema import parse_definition
    from worker import dispatch

    admin_url = os.environ.get(
        "RAILQUAKE_BENCH_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
    )
    broker = os.environ.get("RAILQUAKE_BENCH_REDIS_URL", "redis://127.0.0.1:6379/14")
    name = f"railquake_bench_{secrets.token_hex(4)}"
    queue = f"railquake-bench-{secrets.token_hex(4)}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    if database == "sqlite":
        url = f"sqlite:///{tmp / f'{name}.db'}"
    else:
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
        # warm-up, as on a long-running cluster: every pool process runs a batch before the
        # timed study (its database connection, compiled statements and lazy imports; the
        # kernels are loaded before the pool forks), one small study per process sent at once
        # (a busy process takes no second task)
        warm_ids = []
        with db.session_factory(url)() as s:
            for _ in range(workers):
                warm = studies.create_study(s, "bench", parse_definition(WARM))
                warm_ids.append(warm.id)
            for wid in warm_ids:
                dispatch.dispatch_celery(s, s.get(Study, wid), broker)
        for wid in warm_ids:
            _wait_done(url, wid, 120)
        yield url, broker, proc.pid
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        db.dispose_engines()
        if database != "sqlite":
            with admin.connect() as c:
                c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def run_celery(url: str, broker: str, pid: int, workers: int) -> dict[str, float]:
    """The study through the warmed Celery worker ``pid`` (``workers`` pool processes)."""
    from service.store import db, studies
    from service.store.models import Study
    from service.study.schema import parse_definition
    from worker import dispatch

    with db.session_factory(url)() as s:
        study = studies.create_study(s, "bench", parse_definition(STUDY), workers_hint=workers)
        sid = study.id
    t0, c0, srv0 = time.time(), _proc_tree_cpu(pid), _server_cpu()
    with db.session_factory(url)() as s:
        dispatch.dispatch_celery(s, s.get(Study, sid), broker)
    _wait_done(url, sid, 1800)
    cpu, srv = _proc_tree_cpu(pid) - c0, _server_cpu() - srv0
    with db.session_factory(url)() as s:
        finished = s.get(Study, sid).finished_at  # stamped by the last batch (no polling lag)
    m = _measure(url, sid, finished.timestamp() - t0, workers, cpu)
    m["server_cpu_s"] = srv
    return m


def _server_cpu(names: tuple[str, ...] = ("postgres", "redis-server")) -> float:
    """CPU time (s) of every process of this machine named in ``names`` (the database and
    broker servers, which share the cores with the workers here), from /proc (Linux)."""
    total = 0.0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            name, cpu = _stat(stat)
        except (OSError, ValueError, IndexError):
            continue
        total += cpu if name in names else 0.0
    return total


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
    ap.add_argument(
        "--grid",
        choices=sorted(GRIDS),
        default="fine",
        help="structure grid: fine (26 T_eq x 9 w_s, default) or paper (6 x 9)",
    )
    ap.add_argument(
        "--celery-db",
        nargs="+",
        choices=sorted(CELERY_DB),
        default=["postgresql", "sqlite"],
        help="the Celery runs' database(s): PostgreSQL (the deployment), SQLite (the executor "
        "without a database server taking the workers' cores); default both",
    )
    ap.add_argument(
        "--repeats", type=int, default=3, help="runs of each kind, interleaved (default 3)"
    )
    args = ap.parse_args()
    STUDY["structure"] = dict(GRIDS[args.grid])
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
        print(f"railquake pipeline benchmark: Table 1 sine suite, simplified model, {args.grid} "
              f"grid; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; batch target "
              f"{st.batch_target_seconds} s")  # fmt: skip
        runs: dict[str, list[dict[str, float]]] = {"local1": [], "local2": []}
        runs.update({f"celery-{d}": [] for d in args.celery_db})
        scaling: list[float] = []
        bound: list[float] = []
        if not args.only_celery:
            for rep in range(args.repeats):  # interleaved: the machine's mood hits every kind
                one = run_local(1, tmp, rep)
                print(_line("local, 1 process", one), flush=True)
                two = run_local(2, tmp, rep)
                print(_line("local, 2 processes", two), flush=True)
                runs["local1"].append(one)
                runs["local2"].append(two)
                scaling.append(one["wall_s"] / two["wall_s"])
                bound.append(solver_only_scaling())
                print(f"local scaling 2 vs 1 processes: {scaling[-1]:.2f}x; bare solver in 2 "
                      f"independent processes vs 1: {bound[-1]:.2f}x", flush=True)  # fmt: skip
        for database in args.celery_db if not args.no_celery else ():
            key, label = f"celery-{database}", f"celery {CELERY_DB[database]}, 2 procs"
            with celery_worker(2, tmp, database) as (url, broker, pid):
                for _ in range(args.repeats):
                    runs[key].append(run_celery(url, broker, pid, 2))
                    m = runs[key][-1]
                    print(_line(label, m), flush=True)
                    share = 100 * m["server_cpu_s"] / (2 * m["wall_s"])
                    print(f"    PostgreSQL + Redis server CPU {m['server_cpu_s']:.2f} s = "
                          f"{share:.1f} % of wall x procs (here they share the 2 cores with "
                          "the workers)", flush=True)  # fmt: skip
        print(f"\nmedians of {args.repeats} runs:")
        labels = {"local1": "local, 1 process", "local2": "local, 2 processes"}
        labels.update({f"celery-{d}": f"celery {CELERY_DB[d]}, 2 procs" for d in CELERY_DB})
        for key, ms in runs.items():
            if ms:
                print(
                    f"  {labels[key]:<27} {median(m['cases_per_s'] for m in ms):6.0f} cases/s, "
                    f"not in solver {100 * median(m['non_solver_share'] for m in ms):5.1f} % of "
                    f"wall x procs (target < 10 %), "
                    f"{100 * median(m['non_solver_cpu_share'] for m in ms):5.1f} % of CPU"
                )
        if scaling:
            print(f"  local scaling 2 vs 1 processes: {median(scaling):.2f}x (target >= 1.8x); "
                  f"the machine's bound (bare solver, 2 processes vs 1): {median(bound):.2f}x; "
                  f"pipeline / bound {median(scaling) / median(bound):.2f}")  # fmt: skip
        print(f"load average at the end {os.getloadavg()[0]:.2f} (a shared machine: timings noisy)")


if __name__ == "__main__":
    main()
