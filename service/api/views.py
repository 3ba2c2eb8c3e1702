"""Shaping query results into API answers: a study's axes, case rows and time histories in edge
units (mm, gal, kN). Pure functions; the routes call them after :mod:`service.queries`.
"""

from __future__ import annotations

import math
from typing import Any

from service.api import schemas
from service.study_schema import StudyDefinition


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


def _mm(x: float | None) -> float | None:
    return None if x is None else x * 1e3


def _kn(x: float | None) -> float | None:
    return None if x is None else x / 1e3


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def case_out(info: Any, with_summary: bool = False) -> schemas.CaseOut:
    """A :class:`service.queries.CaseInfo` in edge units (mm, gal, kN)."""
    from solver.units import GAL

    data: dict[str, Any] = {
        "id": info.id,
        "idx": info.idx,
        "model": info.model,
        "T_eq": info.T_eq,
        "w_s": info.w_s,
        "wave": info.wave,
        "amplitude_gal": info.amplitude_gal,
        "period_s": info.period_s,
        "status": "pending",
    }
    r = info.result
    if r is not None:
        acc = r.get("max_abs_acc_m_s2")
        data.update(
            status=r.get("status") or "ok",
            max_disp_mm=_mm(r.get("max_disp_m")),
            residual_disp_mm=_mm(r.get("residual_disp_m")),
            max_abs_acc_gal=None if acc is None else acc / GAL,
            max_force_kN=_kn(r.get("max_force_N")),
            max_flange_force_kN=_kn(r.get("max_flange_force_N")),
            max_creep_force_kN=_kn(r.get("max_creep_force_N")),
            min_wheel_load_ratio=r.get("min_wheel_load_ratio"),
            wheel_unloaded=r.get("wheel_unloaded"),
            n_steps=r.get("n_steps"),
            dt_s=r.get("dt"),
            compute_s=r.get("compute_s"),
        )
    data = {k: _finite(v) for k, v in data.items()}
    if with_summary:
        summ = None
        if info.summary is not None:
            summ = {k: _finite(v) for k, v in info.summary.items()}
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
        if "ratio" in low:
            unit = "-"
        for key, u, f in () if unit == "-" else _HISTORY_UNITS:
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


def study_summary(info: Any) -> schemas.StudySummary:
    """A :class:`service.queries.StudyInfo` as a list item."""
    return schemas.StudySummary.model_validate(info.to_dict())


def study_detail(info: Any) -> schemas.StudyDetail:
    """A :class:`service.queries.StudyInfo` (with its definition) plus the study's axes."""
    data = info.to_dict()
    return schemas.StudyDetail.model_validate({**data, "axes": axes(data["definition"])})
