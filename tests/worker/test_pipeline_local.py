"""The local executor end to end on SQLite: numbers identical to direct solver calls, a process
pool with several writers, progress, cancel, a failing case, and detailed cases when available."""

from __future__ import annotations

import threading
import time

import pytest
from sqlalchemy import func, select

import solver
from service.settings import get_settings
from service.store import case_reads, db, result_grids, studies, study_reads
from service.store.models import Case, ResultRow, Study
from service.study.compute import NotRunnable
from service.study.schema import parse_definition
from worker import batch as wb
from worker import dispatch, local
from worker.recompute import recompute_case


def definition(**over):  # type: ignore[no-untyped-def]
    d = {
        "name": "local",
        "structure": {"T_eq": [0.5, 1.5], "w_s": [18, 350], "hysteresis": "standard"},
        "suites": {"sine": {"periods": {"start": 0.3, "stop": 3.0, "count": 6},
                            "amplitudes_gal": [200, 1000]}},
    }  # fmt: skip
    d.update(over)
    return parse_definition(d)


def stored_peaks(url: str, sid: int) -> dict[tuple, tuple[float | None, str]]:
    """(model, T_eq, w_s, wave, amplitude, period) -> (max_disp_mm, status) of the stored cases."""
    with db.session_factory(url)() as s:
        cases, _ = case_reads.list_cases(s, get_settings().local_owner, sid, limit=10_000)
    return {
        (c.model, c.T_eq, c.w_s, c.wave, c.amplitude_gal, c.period_s): (c.max_disp_mm, c.status)
        for c in cases
    }


def test_pool_results_equal_direct_solver_calls(rq_env, sqlite_url):
    rq_env(batch_target_seconds=0.01, batch_min_seconds=0.002)  # many batches, several writers
    owner = get_settings().local_owner
    defn = definition()
    with db.session_factory(sqlite_url)() as s:
        study = studies.create_study(s, owner, defn)
    assert study.n_batches >= 4
    seen: list[int] = []
    rep = local.run_local(
        study.id, workers=2, db_url=sqlite_url, on_progress=lambda k, n: seen.append(k)
    )
    assert rep.status == "done" and rep.n_computed == study.n_cases == 48
    assert seen == sorted(seen) and seen[-1] == 48
    peaks = stored_peaks(sqlite_url, study.id)
    assert len(peaks) == 48
    for (_model, T, w, _wave, amp, period), (d, status) in peaks.items():
        ref = solver.run_simplified(solver.Structure(T, w), solver.Motion.sine(period, amp))
        assert d == ref.max_disp_m * 1e3 and status == ref.status  # bit-identical (mm)
    # running it again changes nothing
    again = local.run_local(study.id, workers=2, db_url=sqlite_url)
    assert again.n_computed == 0 and stored_peaks(sqlite_url, study.id) == peaks
    with db.session_factory(sqlite_url)() as s:  # the counter of concurrent writers is exact
        assert s.get(Study, study.id).n_results == 48


def test_inline_equals_pool_and_solver_dt_is_used(rq_env, sqlite_url):
    owner = get_settings().local_owner
    defn = definition(solver={"dt": 0.002}, structure={"T_eq": [1.0], "w_s": [100]})
    with db.session_factory(sqlite_url)() as s:
        a = studies.create_study(s, owner, defn)
        b = studies.create_study(s, owner, defn)
    local.run_local(a.id, db_url=sqlite_url, inline=True)
    local.run_local(b.id, workers=2, db_url=sqlite_url)
    pa, pb = stored_peaks(sqlite_url, a.id), stored_peaks(sqlite_url, b.id)
    assert pa == pb and len(pa) == 12
    with db.session_factory(sqlite_url)() as s:
        dts = set(s.scalars(select(ResultRow.dt).where(ResultRow.study_id == a.id)))
        assert dts == {0.002}
        # the stored summary (columns + JSON) is the solver's Result.summary()
        cases, _ = case_reads.list_cases(s, owner, a.id, limit=1)
        c = case_reads.get_case(s, owner, a.id, cases[0].id)
        ref = solver.run_simplified(
            solver.Structure(c.T_eq, c.w_s),
            solver.Motion.sine(c.period_s, c.amplitude_gal),
            dt=0.002,
        ).summary()
        assert c.summary == ref


def test_cancel_stops_pending_batches(rq_env, sqlite_url):
    rq_env(batch_target_seconds=0.01, batch_min_seconds=0.002)
    owner = get_settings().local_owner
    defn = definition(
        structure={"T_eq": [0.5, 1.0, 1.5, 2.0], "w_s": [18, 100, 350]},
        suites={"sine": {"periods": {"count": 40}, "amplitudes_gal": [200]}},
    )
    with db.session_factory(sqlite_url)() as s:
        study = studies.create_study(s, owner, defn)
    sid, n = study.id, study.n_cases
    assert study.n_batches >= 10
    cancelled = threading.Event()

    def cancel_soon(k: int, _n: int) -> None:
        if k > 0 and not cancelled.is_set():
            with db.session_factory(sqlite_url)() as s:
                studies.cancel_study(s, owner, sid)
            cancelled.set()

    rep = local.run_local(sid, workers=1, db_url=sqlite_url, on_progress=cancel_soon)
    assert rep.cancelled and rep.status == "cancelled"
    with db.session_factory(sqlite_url)() as s:
        done = s.scalar(select(func.count()).where(ResultRow.study_id == sid))
        assert 0 < done < n
        time.sleep(0.3)
        assert s.scalar(select(func.count()).where(ResultRow.study_id == sid)) == done
    # resumed, it runs again: only the missing cases are computed
    with db.session_factory(sqlite_url)() as s:
        assert dispatch.resume_study(s, owner, sid).status == "queued"
    rep = local.run_local(sid, workers=2, db_url=sqlite_url)
    assert rep.status == "done" and rep.n_computed == n - done


def test_failing_case_fails_the_study_with_its_message(rq_env, sqlite_url, monkeypatch):
    owner = get_settings().local_owner
    with db.session_factory(sqlite_url)() as s:
        study = studies.create_study(s, owner, definition())

    def boom(defn, c, records=None, record=False):  # type: ignore[no-untyped-def]
        raise FloatingPointError("synthetic failure")

    monkeypatch.setattr(wb, "compute_case", boom)
    with pytest.raises(wb.BatchError, match="synthetic failure"):
        local.run_local(study.id, db_url=sqlite_url, inline=True)
    with db.session_factory(sqlite_url)() as s:
        info = study_reads.study_status(s, owner, study.id)
    assert info.status == "failed" and "FloatingPointError: synthetic failure" in info.error


def test_a_batch_that_kills_its_process_fails_the_study_naming_it(rq_env, sqlite_url, monkeypatch):
    """A case that kills the process running it (as the OS does for memory): the pool breaks
    and every running batch is lost; those are rerun alone, so that only the culprit is charged
    with its starts, and after max_batch_starts it fails the study with a message naming it
    (no traceback, no study left running forever, the results stored so far kept)."""
    import os

    rq_env(batch_target_seconds=0.01, batch_min_seconds=0.002, max_batch_starts=2)
    owner = get_settings().local_owner
    with db.session_factory(sqlite_url)() as s:
        study = studies.create_study(s, owner, definition())
        sid = study.id
        cases = list(s.execute(select(Case.id, Case.batch, Case.T_eq, Case.w_s, Case.period_s,
                                      Case.amplitude_gal)
                               .where(Case.study_id == sid).order_by(Case.idx)))  # fmt: skip
    assert max(c.batch for c in cases) >= 3
    poison = cases[len(cases) // 2 + 3]  # one case of a middle batch
    key = (poison.T_eq, poison.w_s, poison.period_s, poison.amplitude_gal)
    real = wb.compute_case

    def dies(defn, c, records=None, record=False):  # type: ignore[no-untyped-def]
        if (c.T_eq, c.w_s, c.period_s, c.amplitude_gal) == key:
            os._exit(137)  # as a SIGKILL: no exception, no clean-up
        return real(defn, c, records, record)

    monkeypatch.setattr(wb, "compute_case", dies)
    with pytest.raises(wb.BatchError, match=f"batch {poison.batch} was started 2 times"):
        local.run_local(sid, workers=2, db_url=sqlite_url)
    with db.session_factory(sqlite_url)() as s:
        st = s.get(Study, sid)
        stored = s.scalar(select(func.count()).where(ResultRow.study_id == sid))
        culprit = s.scalar(
            select(func.count())
            .select_from(ResultRow)
            .join(Case, Case.id == ResultRow.case_id)
            .where(Case.study_id == sid, Case.batch == poison.batch)
        )
    assert st.status == "failed" and f"batch {poison.batch} was started" in st.error
    assert culprit == 0 and stored == st.n_results < st.n_cases
    # resumed without the fault, the study completes: nothing stored is lost or duplicated
    monkeypatch.setattr(wb, "compute_case", real)
    rq_env(batch_target_seconds=0.01, batch_min_seconds=0.002, max_batch_starts=3)
    with db.session_factory(sqlite_url)() as s:
        dispatch.resume_study(s, owner, sid)
    rep = local.run_local(sid, workers=2, db_url=sqlite_url)
    assert rep.status == "done" and rep.n_computed == st.n_cases - stored


def test_a_few_detailed_cases(rq_env, sqlite_url):
    owner = get_settings().local_owner
    defn = definition(
        models=["simplified", "detailed"],
        structure={"T_eq": [0.5], "w_s": [18]},
        suites={"sine": {"periods": [0.5, 1.3], "amplitudes_gal": [200], "cycles": 3,
                         "free_vibration_s": 1.0}},
        vehicle={"keep_on_track": True},
    )  # fmt: skip
    with db.session_factory(sqlite_url)() as s:
        study = studies.create_study(s, owner, defn)
    rep = local.run_local(study.id, db_url=sqlite_url, inline=True)
    assert rep.status == "done"
    with db.session_factory(sqlite_url)() as s:
        cases, _ = case_reads.list_cases(s, owner, study.id, model="detailed")
        for c in cases:
            direct = recompute_case(s, owner, study.id, c.id, record=False)
            assert c.max_disp_mm == direct.max_disp_m * 1e3  # deterministic rerun
            assert c.status in ("ok", "wheel_unloaded", "derailed", "diverged")
            assert c.max_flange_force_kN is not None
        grid = result_grids.correlation_grid(s, owner, study.id)
        assert len(grid) == 1 and grid[0].n_points[0][0] + grid[0].n_excluded[0][0] == 2


def test_an_unknown_vehicle_field_is_refused_before_anything_is_stored(rq_env, sqlite_url):
    defn = definition(models=["detailed"], vehicle={"overrides": {"no_such_field": 1.0}})
    with db.session_factory(sqlite_url)() as s:
        with pytest.raises(NotRunnable, match="vehicle.overrides: unknown field.*no_such_field"):
            studies.create_study(s, "x", defn)
        assert s.scalar(select(func.count()).select_from(Study)) == 0
