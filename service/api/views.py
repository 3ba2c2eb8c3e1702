"""Shaping stored rows into API answers: study summaries, axes, case rows in mm, gal and kN.

Pure functions of a Session (and an owner where rows are looked up); the routes call them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.api import schemas
from service.models import ResultRow, Study, utcnow
from service.study_schema import StudyDefinition

OUTCOMES = ("ok", "wheel_unloaded", "derailed", "diverged")


def result_counts(session: Session, study_ids: Sequence[int]) -> dict[int, dict[str, int]]:
    """Results stored per study and outcome: ``{study_id: {status: count}}``."""
    if not study_ids:
        return {}
    out: dict[int, dict[str, int]] = {i: {} for i in study_ids}
    rows = session.execute(
        select(ResultRow.study_id, ResultRow.status, func.count())
        .where(ResultRow.study_id.in_(list(study_ids)))
        .group_by(ResultRow.study_id, ResultRow.status)
    )
    for sid, st, n in rows:
        out[sid][st] = int(n)
    return out


def _elapsed(study: Study) -> float | None:
    if study.started_at is None:
        return None
    end = study.finished_at or utcnow()
    start = study.started_at
    if start.tzinfo is None and end.tzinfo is not None:
        end = end.replace(tzinfo=None)
    elif start.tzinfo is not None and end.tzinfo is None:
        start = start.replace(tzinfo=None)
    return max(0.0, (end - start).total_seconds())


def summary(study: Study, counts: dict[str, int]) -> schemas.StudySummary:
    """The summary of ``study`` given its result counts by outcome."""
    done = sum(counts.values())
    return schemas.StudySummary(
        id=study.id,
        name=study.name,
        status=study.status,
        n_cases=study.n_cases,
        n_done=done,
        progress=(done / study.n_cases) if study.n_cases else 1.0,
        executor=study.executor,
        created_at=study.created_at,
        started_at=study.started_at,
        finished_at=study.finished_at,
        elapsed_s=_elapsed(study),
    )


def axes(definition: dict[str, Any]) -> schemas.Axes:
    """The case coordinates of a stored (resolved) definition."""
    defn = StudyDefinition.model_validate(definition)
    s = defn.suites
    motions: list[str] = []
    if s.design is not None:
        motions += [f"design:{n}" for n in s.design.names()]
    if s.records is not None:
        motions += [f"record:{i}" for i in s.records.motion_ids]
    return schemas.Axes(
        models=list(defn.models),
        T_eq=sorted(float(x) for x in defn.structure.T_eq),
        w_s=sorted(float(x) for x in defn.structure.w_s),
        amplitudes_gal=sorted(float(a) for a in s.sine.amplitudes_gal) if s.sine else [],
        periods_s=sorted(s.sine.period_values()) if s.sine else [],
        motions=motions,
    )


def detail(study: Study, counts: dict[str, int]) -> schemas.StudyDetail:
    """Everything about ``study`` (no results)."""
    base = summary(study, counts).model_dump()
    full = {"pending": max(0, study.n_cases - base["n_done"])}
    for k in OUTCOMES:
        full[k] = counts.get(k, 0)
    for k, v in counts.items():
        full.setdefault(k, v)
    return schemas.StudyDetail(
        **base,
        counts=full,
        n_batches=study.n_batches,
        est_compute_s=study.est_compute_s,
        error=study.error,
        railquake_version=study.railquake_version,
        definition_hash=study.definition_hash,
        definition=study.definition,
        axes=axes(study.definition),
    )


def owned_studies(
    session: Session, owner: str, limit: int, offset: int, status: str | None = None
) -> tuple[list[Study], int]:
    """A page of ``owner``'s studies (newest first) and their total."""
    where = [Study.owner == owner]
    if status:
        where.append(Study.status == status)
    total = session.scalar(select(func.count()).select_from(Study).where(*where)) or 0
    rows = list(
        session.scalars(
            select(Study).where(*where).order_by(Study.id.desc()).limit(limit).offset(offset)
        )
    )
    return rows, int(total)


def _mm(x: float | None) -> float | None:
    return None if x is None else x * 1e3


def _kn(x: float | None) -> float | None:
    return None if x is None else x / 1e3


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def case_out(case: Any, result: Any | None, with_summary: bool = False) -> schemas.CaseOut:
    """A case row (and its result row, if any) in edge units (mm, gal, kN)."""
    from solver.units import GAL

    data: dict[str, Any] = {
        "id": case.id,
        "model": case.model,
        "T_eq": case.T_eq,
        "w_s": case.w_s,
        "wave": case.wave,
        "amplitude_gal": case.amplitude_gal,
        "period_s": case.period_s,
        "status": "pending",
    }
    if result is not None:
        acc = result.max_abs_acc_m_s2
        data.update(
            status=result.status,
            max_disp_mm=_mm(result.max_disp_m),
            residual_disp_mm=_mm(result.residual_disp_m),
            max_abs_acc_gal=None if acc is None else acc / GAL,
            max_force_kN=_kn(result.max_force_N),
            max_flange_force_kN=_kn(result.max_flange_force_N),
            max_creep_force_kN=_kn(result.max_creep_force_N),
            min_wheel_load_ratio=result.min_wheel_load_ratio,
            wheel_unloaded=result.wheel_unloaded,
            n_steps=result.n_steps,
            dt_s=result.dt,
            compute_s=result.compute_s,
        )
    data = {k: _finite(v) for k, v in data.items()}
    if with_summary:
        summ = None
        if result is not None:
            summ = {k: _finite(v) for k, v in (result.summary or {}).items()}
        return schemas.CaseDetail(**data, summary=summ)
    return schemas.CaseOut(**data)


#: recorded history name -> (unit, factor from SI)
_HISTORY_UNITS = (
    ("acc", "gal", 100.0),
    ("disp", "mm", 1e3),
    ("vel", "mm/s", 1e3),
    ("force", "kN", 1e-3),
)


def history_answer(case: Any, result: Any, max_points: int) -> schemas.HistoryAnswer:
    """The recorded histories of a recomputed ``result``, in edge units, at most ``max_points``."""
    import numpy as np

    hist = result.history or {}
    t = np.asarray(hist.get("t", []), dtype=float)
    n_full = int(t.size)
    step = max(1, math.ceil(n_full / max_points)) if n_full else 1
    series: dict[str, schemas.HistorySeries] = {}
    for name, values in hist.items():
        if name == "t":
            continue
        arr = np.asarray(values, dtype=float)
        if arr.ndim != 1 or arr.size != n_full:
            continue  # per-wheel matrices and the like: not a single time history
        unit, factor = "SI", 1.0
        low = name.lower()
        for key, u, f in _HISTORY_UNITS:
            if key in low:
                unit, factor = u, f
                break
        vals = arr[::step] * factor
        series[name] = schemas.HistorySeries(
            unit=unit, values=[None if not math.isfinite(v) else v for v in vals.tolist()]
        )
    return schemas.HistoryAnswer(
        case_id=case.id,
        model=case.model,
        status=result.status,
        dt_s=float(result.dt) * step,
        n_points_full=n_full,
        n_points=int(t[::step].size),
        t_s=t[::step].tolist(),
        series=series,
    )
