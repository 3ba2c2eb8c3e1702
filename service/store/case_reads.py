"""Reading a study's cases: a filtered page of them, or one with its stored result summary.

:class:`CaseInfo` is the one shape of a case (the API's response body, what the CLI reads): its
coordinates and, once computed, its outcome and peaks with the unit in each field name
(displacements mm, acceleration gal, forces kN, times s). :class:`CaseDetail` adds the stored
``Result.summary()`` (SI units, the solver's names). Another owner's study raises
:class:`NotFound`.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, Field
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.store.coordinates import near
from service.store.models import Case, ResultRow
from service.store.results import full_summary
from service.store.studies import NotFound, get_owned_study
from solver.units import GAL

__all__ = ["CaseDetail", "CaseInfo", "NotFound", "case_info", "get_case", "list_cases"]


class CaseInfo(BaseModel):
    """A case's coordinates and, when computed, its peaks and outcome (mm, gal, kN, s)."""

    id: int
    idx: int = Field(description="position in the study's expansion order")
    model: str
    T_eq: float = Field(description="s")
    w_s: float = Field(description="kN/m")
    wave: str = Field(description="sine, design:<level>/<ground> or record:<motion id>")
    amplitude_gal: float = Field(description="sine amplitude (0 for other motions), gal")
    period_s: float = Field(description="sine input period (0 for other motions), s")
    status: str = Field(description="pending, or the result's: ok, wheel_unloaded, derailed, ...")
    max_disp_mm: float | None = None
    residual_disp_mm: float | None = None
    max_abs_acc_gal: float | None = None
    max_force_kN: float | None = None
    max_flange_force_kN: float | None = None
    max_creep_force_kN: float | None = None
    min_wheel_load_ratio: float | None = None
    wheel_unloaded: bool | None = None
    n_steps: int | None = None
    dt_s: float | None = None
    compute_s: float | None = None


class CaseDetail(CaseInfo):
    """A case with the stored result summary (SI units, the solver's names)."""

    summary: dict[str, Any] | None = None


def _finite(x: Any) -> Any:
    """``x``, or None for a float NaN or infinity."""
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _scaled(x: float | None, factor: float) -> float | None:
    """``x * factor`` (a unit change), None for a missing or non-finite value."""
    return None if x is None or not math.isfinite(x) else x * factor


def _result_fields(r: ResultRow) -> dict[str, Any]:
    """The :class:`CaseInfo` fields of a stored result, in the shape's units."""
    return {
        "status": r.status or "ok",
        "max_disp_mm": _scaled(r.max_disp_m, 1e3),
        "residual_disp_mm": _scaled(r.residual_disp_m, 1e3),
        "max_abs_acc_gal": _scaled(r.max_abs_acc_m_s2, 1.0 / GAL),
        "max_force_kN": _scaled(r.max_force_N, 1e-3),
        "max_flange_force_kN": _scaled(r.max_flange_force_N, 1e-3),
        "max_creep_force_kN": _scaled(r.max_creep_force_N, 1e-3),
        "min_wheel_load_ratio": _finite(r.min_wheel_load_ratio),
        "wheel_unloaded": r.wheel_unloaded,
        "n_steps": r.n_steps,
        "dt_s": _finite(r.dt),
        "compute_s": _finite(r.compute_s),
    }


def _coordinates(c: Case) -> dict[str, Any]:
    return {
        "id": c.id,
        "idx": c.idx,
        "model": c.model,
        "T_eq": c.T_eq,
        "w_s": c.w_s,
        "wave": c.wave,
        "amplitude_gal": c.amplitude_gal,
        "period_s": c.period_s,
    }


def case_info(c: Case, r: ResultRow | None) -> CaseInfo:
    """The :class:`CaseInfo` of a stored case and its result (None while pending)."""
    if r is None:
        return CaseInfo(**_coordinates(c), status="pending")
    return CaseInfo(**_coordinates(c), **_result_fields(r))


def list_cases(
    session: Session,
    owner: str,
    study_id: int,
    *,
    model: str | None = None,
    T_eq: float | None = None,
    w_s: float | None = None,
    wave: str | None = None,
    amplitude: float | None = None,
    period: float | None = None,
    status: str | None = None,
    offset: int = 0,
    limit: int = 100,
) -> tuple[list[CaseInfo], int]:
    """A page of the study's cases in expansion order, filtered, and the filtered total.

    Filters: ``T_eq`` and ``period`` in s, ``w_s`` in kN/m, ``amplitude`` in gal, ``wave`` a wave
    key; ``status`` a result status (ok, wheel_unloaded, derailed, diverged) or ``pending``.
    """
    if offset < 0 or not (1 <= limit <= 10_000):
        raise ValueError("offset must be >= 0 and limit in 1..10000")
    get_owned_study(session, owner, study_id)
    q = (
        select(Case, ResultRow)
        .outerjoin(ResultRow, ResultRow.case_id == Case.id)
        .where(Case.study_id == study_id)
    )
    if model is not None:
        q = q.where(Case.model == model)
    if wave is not None:
        q = q.where(Case.wave == wave)
    coords = ((Case.T_eq, T_eq), (Case.w_s, w_s), (Case.amplitude_gal, amplitude))
    for column, value in (*coords, (Case.period_s, period)):
        if value is not None:
            q = q.where(near(column, value))
    if status == "pending":
        q = q.where(ResultRow.case_id.is_(None))
    elif status is not None:
        q = q.where(ResultRow.status == status)
    total = session.scalar(select(func.count()).select_from(q.subquery())) or 0
    rows = session.execute(q.order_by(Case.idx).offset(offset).limit(limit)).all()
    return [case_info(c, r) for c, r in rows], int(total)


def get_case(session: Session, owner: str, study_id: int, case_id: int) -> CaseDetail:
    """One case with its full result summary (None while it is pending)."""
    get_owned_study(session, owner, study_id)
    c = session.get(Case, case_id)
    if c is None or c.study_id != study_id:
        raise NotFound(f"case {case_id}: not found in study {study_id}")
    r = session.get(ResultRow, case_id)
    summary = None if r is None else {k: _finite(v) for k, v in full_summary(r).items()}
    return CaseDetail(**case_info(c, r).model_dump(), summary=summary)
