"""Queries over stored studies, shared by the CLI and the API: plain functions, plain results.

Every function takes a Session and the caller's ``owner``; another owner's study (or one that
does not exist) raises :class:`NotFound`. Results are dataclasses with ``to_dict()`` (JSON-ready:
NaN becomes None). Units: displacements in mm (``*_mm``), periods in s, w_s in kN/m, amplitudes
in gal, forces in N.

Truncated cases are never averaged silently: the spectra carry each point's status; a correlation
coefficient (Pearson over the sine periods, solver.metrics.correlation) is computed over the
periods where both models finished (status ``ok`` or ``wheel_unloaded``) and reports how many
points it used (``n_points``), how many were left out because a run stopped early (``derailed``,
``diverged``: ``n_excluded``) and how many are not computed yet (``n_pending``); a displacement
ratio whose either run stopped early is None with both statuses given.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from sqlalchemy import ColumnElement, Row, func, select
from sqlalchemy.orm import Session

from service.execution import NotFound, get_owned, get_owned_study
from service.models import Case, MotionRow, ResultRow, Study
from worker.batch import full_summary

__all__ = [
    "NotFound",
    "StudyInfo",
    "SpectrumSeries",
    "CorrelationGrid",
    "RatioGrid",
    "CaseInfo",
    "study_status",
    "list_studies",
    "outcome_counts",
    "spectra",
    "correlation_grid",
    "ratio_grid",
    "list_cases",
    "get_case",
    "write_cases_csv",
    "export_csv",
    "store_motion",
    "get_motion",
    "list_motions",
    "load_motion",
]

USABLE = ("ok", "wheel_unloaded")  # runs that went to the end of the motion
OUTCOMES = ("ok", "wheel_unloaded", "derailed", "diverged")


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, datetime):
        return _aware(v).isoformat()
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


class _Dict:
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (NaN -> None, datetimes -> ISO 8601)."""
        return _clean(dataclasses.asdict(self))  # type: ignore[call-overload,no-any-return]


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _near(col: Any, v: float) -> ColumnElement[bool]:
    tol = 1e-9 * max(1.0, abs(v))
    return col.between(v - tol, v + tol)


# ----------------------------------------------------------------------------- studies
@dataclass
class StudyInfo(_Dict):
    """A study's state. ``progress`` = results stored / cases (0-1); times in s."""

    id: int
    owner: str
    name: str
    status: str
    n_cases: int
    n_results: int
    progress: float
    n_batches: int
    est_compute_s: float
    executor: str | None
    railquake_version: str
    definition_hash: str
    error: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    elapsed_s: float | None
    outcomes: dict[str, dict[str, int]] = field(default_factory=dict)
    definition: dict[str, Any] | None = None


def _info(
    study: Study,
    n_results: int,
    outcomes: dict[str, dict[str, int]] | None = None,
    with_definition: bool = False,
) -> StudyInfo:
    elapsed = None
    if study.started_at is not None:
        end = _aware(study.finished_at) if study.finished_at else datetime.now(UTC)
        elapsed = (end - _aware(study.started_at)).total_seconds()
    return StudyInfo(
        id=study.id,
        owner=study.owner,
        name=study.name,
        status=study.status,
        n_cases=study.n_cases,
        n_results=n_results,
        progress=(n_results / study.n_cases) if study.n_cases else 1.0,
        n_batches=study.n_batches,
        est_compute_s=study.est_compute_s,
        executor=study.executor,
        railquake_version=study.railquake_version,
        definition_hash=study.definition_hash,
        error=study.error,
        created_at=study.created_at,
        started_at=study.started_at,
        finished_at=study.finished_at,
        elapsed_s=elapsed,
        outcomes=outcomes or {},
        definition=study.definition if with_definition else None,
    )


def outcome_counts(session: Session, owner: str, study_id: int) -> dict[str, dict[str, int]]:
    """Per model: cases by outcome (ok, wheel_unloaded, derailed, diverged), pending, total.

    ``wheel_unloaded`` counts every case in which a wheel load reached zero, whatever its final
    status (a derailed case may have unloaded a wheel first); the other keys partition the cases.
    """
    get_owned_study(session, owner, study_id)
    return _outcomes(session, study_id)


def _outcomes(session: Session, study_id: int) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    totals = session.execute(
        select(Case.model, func.count()).where(Case.study_id == study_id).group_by(Case.model)
    ).all()
    for model, n in totals:
        out[model] = {k: 0 for k in OUTCOMES} | {"pending": int(n), "total": int(n)}
    rows = session.execute(
        select(Case.model, ResultRow.status, ResultRow.wheel_unloaded, func.count())
        .join(ResultRow, ResultRow.case_id == Case.id)
        .where(Case.study_id == study_id)
        .group_by(Case.model, ResultRow.status, ResultRow.wheel_unloaded)
    ).all()
    for model, status, unloaded, n in rows:
        d = out[model]
        d["pending"] -= int(n)
        key = status if status in OUTCOMES else "ok"
        if key == "wheel_unloaded":
            d["wheel_unloaded"] += int(n)
            continue
        d[key] += int(n)
        if unloaded:
            d["wheel_unloaded"] += int(n)
    return out


def study_status(
    session: Session,
    owner: str,
    study_id: int,
    with_definition: bool = False,
    with_outcomes: bool = True,
) -> StudyInfo:
    """Status, counts, progress, outcomes and timings of one study.

    ``with_outcomes=False`` leaves the outcome counts out (empty): the rest is one row, cheap
    to poll while a study runs, whereas the outcomes join every result of the study.
    """
    study = get_owned_study(session, owner, study_id)
    outcomes = _outcomes(session, study_id) if with_outcomes else None
    return _info(study, study.n_results, outcomes, with_definition)


def list_studies(
    session: Session, owner: str, offset: int = 0, limit: int = 50
) -> tuple[list[StudyInfo], int]:
    """The owner's studies, newest first, and the total count (for pagination)."""
    if offset < 0 or not (1 <= limit <= 1000):
        raise ValueError("offset must be >= 0 and limit in 1..1000")
    total = session.scalar(select(func.count()).where(Study.owner == owner)) or 0
    studies = list(
        session.scalars(
            select(Study)
            .where(Study.owner == owner)
            .order_by(Study.id.desc())
            .offset(offset)
            .limit(limit)
        )
    )
    return [_info(s, s.n_results) for s in studies], int(total)


# ----------------------------------------------------------------------------- spectra
@dataclass
class SpectrumSeries(_Dict):
    """Displacement response spectrum of one (model, T_eq, w_s, amplitude): peak |disp| (mm) per
    sine period (s), ascending; None (and status None) where not computed yet."""

    model: str
    T_eq: float
    w_s: float
    amplitude_gal: float
    periods_s: list[float]
    max_disp_mm: list[float | None]
    status: list[str | None]


def _sine_rows(
    session: Session, study_id: int, filters: list[Any], ordered: bool = True
) -> Sequence[Row[str, float, float, float, float, float, str]]:
    """(model, T_eq, w_s, amplitude_gal, period_s, max_disp_m, status) of the sine cases;
    the last two None where the case has no result yet (outer join); ``ordered``: sorted by
    those coordinates (the database's sort; the array computations need none)."""
    q = (
        select(
            Case.model,
            Case.T_eq,
            Case.w_s,
            Case.amplitude_gal,
            Case.period_s,
            ResultRow.max_disp_m,
            ResultRow.status,
        )
        .outerjoin(ResultRow, ResultRow.case_id == Case.id)
        .where(Case.study_id == study_id, Case.wave == "sine", *filters)
    )
    if ordered:
        q = q.order_by(Case.model, Case.T_eq, Case.w_s, Case.amplitude_gal, Case.period_s)
    return session.execute(q).all()


def spectra(
    session: Session,
    owner: str,
    study_id: int,
    model: str | None = None,
    T_eq: float | None = None,
    w_s: float | None = None,
    amplitude: float | None = None,
) -> list[SpectrumSeries]:
    """Response spectra of the study's sine cases, optionally filtered (T_eq s, w_s kN/m,
    amplitude gal)."""
    get_owned_study(session, owner, study_id)
    filters: list[Any] = []
    if model is not None:
        filters.append(Case.model == model)
    if T_eq is not None:
        filters.append(_near(Case.T_eq, T_eq))
    if w_s is not None:
        filters.append(_near(Case.w_s, w_s))
    if amplitude is not None:
        filters.append(_near(Case.amplitude_gal, amplitude))
    series: dict[tuple[str, float, float, float], SpectrumSeries] = {}
    for m, T, w, a, p, d, st in _sine_rows(session, study_id, filters):
        key = (m, T, w, a)
        s = series.get(key)
        if s is None:
            s = series[key] = SpectrumSeries(m, T, w, a, [], [], [])
        s.periods_s.append(p)
        s.max_disp_mm.append(None if d is None else d * 1e3)
        s.status.append(st)
    return list(series.values())


# ----------------------------------------------------------------------------- correlation
@dataclass
class CorrelationGrid(_Dict):
    """Pearson correlation of the detailed and simplified spectra, for one amplitude (gal):
    ``r[i][j]`` for ``T_eq[i]`` (s) and ``w_s[j]`` (kN/m); None where undefined (fewer than two
    usable periods, or a constant spectrum). See the module docstring for the counts."""

    amplitude_gal: float
    T_eq: list[float]
    w_s: list[float]
    r: list[list[float | None]]
    n_points: list[list[int]]
    n_excluded: list[list[int]]
    n_pending: list[list[int]]

    @property
    def complete(self) -> bool:
        """True when every coefficient used every period."""
        return not any(any(row) for row in self.n_excluded) and not any(
            any(row) for row in self.n_pending
        )


def correlation_grid(
    session: Session, owner: str, study_id: int, amplitude: float | None = None
) -> list[CorrelationGrid]:
    """Correlation grids (T_eq × w_s), one per sine amplitude (or only ``amplitude``, gal).

    Empty when the study does not have both models or no sine suite. Computed on arrays
    (amplitude × T_eq × w_s × period × model): the Pearson coefficient of each cell over its
    usable periods, as :func:`solver.metrics.correlation` (two-pass, about the means).
    """
    get_owned_study(session, owner, study_id)
    filters: list[Any] = [Case.model.in_(("simplified", "detailed"))]
    if amplitude is not None:
        filters.append(_near(Case.amplitude_gal, amplitude))
    rows = _sine_rows(session, study_id, filters, ordered=False)
    if not rows:
        return []
    model, T, w, a, p, disp, st = zip(*rows, strict=True)
    if set(model) != {"simplified", "detailed"}:
        return []
    axes = [np.unique(np.asarray(v, dtype=np.float64)) for v in (a, T, w, p)]
    idx = tuple(
        np.searchsorted(ax, np.asarray(v, dtype=np.float64))
        for ax, v in zip(axes, (a, T, w, p), strict=True)
    )
    shape = tuple(len(ax) for ax in axes) + (2,)
    mi = np.fromiter((m == "detailed" for m in model), dtype=np.intp, count=len(model))
    at = idx + (mi,)
    exists = np.zeros(shape, dtype=bool)  # a case of this model at this point
    stored = np.zeros(shape, dtype=bool)  # ... with its result
    usable = np.zeros(shape, dtype=bool)  # ... a run that went to the end, with a finite peak
    peak = np.zeros(shape)
    exists[at] = True
    stored[at] = np.fromiter((x is not None for x in st), dtype=bool, count=len(st))
    d = np.fromiter((np.nan if v is None else v for v in disp), dtype=np.float64, count=len(disp))
    usable[at] = np.fromiter((x in USABLE for x in st), dtype=bool, count=len(st)) & np.isfinite(d)
    peak[at] = np.where(np.isfinite(d), d, 0.0)
    point = exists.any(axis=-1)  # the (amplitude, T_eq, w_s, period) points of the study
    both = stored.all(axis=-1)
    use = usable.all(axis=-1)
    n_points = use.sum(axis=-1)
    n_pending = (point & ~both).sum(axis=-1)
    n_excluded = (point & both & ~use).sum(axis=-1)
    # Pearson over the usable periods (x: detailed, y: simplified), about the means
    x, y = np.where(use, peak[..., 1], 0.0), np.where(use, peak[..., 0], 0.0)
    n = np.maximum(n_points, 1)[..., None]
    xd = np.where(use, x - x.sum(axis=-1, keepdims=True) / n, 0.0)
    yd = np.where(use, y - y.sum(axis=-1, keepdims=True) / n, 0.0)
    den = np.sqrt((xd * xd).sum(axis=-1) * (yd * yd).sum(axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (xd * yd).sum(axis=-1) / den
    defined = (n_points >= 2) & (den > 0.0) & np.isfinite(r)
    amps, Ts, ws = (ax.tolist() for ax in axes[:3])
    grids = []
    for k, amp in enumerate(amps):
        cell = [[float(r[k, i, j]) if defined[k, i, j] else None for j in range(len(ws))]
                for i in range(len(Ts))]  # fmt: skip
        grids.append(
            CorrelationGrid(
                amp,
                Ts,
                ws,
                cell,
                n_points[k].tolist(),
                n_excluded[k].tolist(),
                n_pending[k].tolist(),
            )  # fmt: skip
        )
    return grids


# ----------------------------------------------------------------------------- ratios
@dataclass
class RatioGrid(_Dict):
    """Displacement ratio peak simplified / peak detailed for one motion (design or record):
    ``ratio[i][j]`` for ``T_eq[i]`` (s), ``w_s[j]`` (kN/m); the peaks in mm and both statuses."""

    wave: str
    T_eq: list[float]
    w_s: list[float]
    ratio: list[list[float | None]]
    simplified_mm: list[list[float | None]]
    detailed_mm: list[list[float | None]]
    simplified_status: list[list[str | None]]
    detailed_status: list[list[str | None]]


def ratio_grid(
    session: Session, owner: str, study_id: int, motion: str | None = None
) -> list[RatioGrid]:
    """Ratio grids (T_eq × w_s), one per non-sine motion (``"design:L1/G3"``, ``"record:5"``;
    ``motion`` selects one, with or without its ``design:`` prefix)."""
    get_owned_study(session, owner, study_id)
    filters: list[Any] = [Case.wave != "sine"]
    if motion is not None:
        waves = [motion] if ":" in motion else [f"design:{motion}", f"record:{motion}"]
        filters.append(Case.wave.in_(waves))
    rows = session.execute(
        select(Case.wave, Case.model, Case.T_eq, Case.w_s, ResultRow.max_disp_m, ResultRow.status)
        .outerjoin(ResultRow, ResultRow.case_id == Case.id)
        .where(Case.study_id == study_id, *filters)
        .order_by(Case.idx)
    ).all()
    Peak = tuple[float | None, str | None]  # (max_disp_m, status)
    by_wave: dict[str, dict[tuple[float, float, str], Peak]] = {}
    for wave, m, T, w, disp, st in rows:
        by_wave.setdefault(wave, {})[(T, w, m)] = (disp, st)
    none: Peak = (None, None)
    grids = []
    for wave, vals in by_wave.items():
        Ts = sorted({k[0] for k in vals})
        ws = sorted({k[1] for k in vals})

        mm: list[list[list[float | None]]] = [[[None] * len(ws) for _ in Ts] for _ in range(3)]
        sts: list[list[list[str | None]]] = [[[None] * len(ws) for _ in Ts] for _ in range(2)]
        g = RatioGrid(wave, Ts, ws, mm[0], mm[1], mm[2], sts[0], sts[1])
        for i, T in enumerate(Ts):
            for j, w in enumerate(ws):
                s_d, s_st = vals.get((T, w, "simplified"), none)
                d_d, d_st = vals.get((T, w, "detailed"), none)
                g.simplified_mm[i][j] = None if s_d is None else s_d * 1e3
                g.detailed_mm[i][j] = None if d_d is None else d_d * 1e3
                g.simplified_status[i][j] = s_st
                g.detailed_status[i][j] = d_st
                if s_st in USABLE and d_st in USABLE and s_d is not None and d_d and d_d > 0:
                    g.ratio[i][j] = s_d / d_d
        grids.append(g)
    return grids


# ----------------------------------------------------------------------------- cases
RESULT_FIELDS = (
    "status",
    "wheel_unloaded",
    "max_disp_m",
    "residual_disp_m",
    "max_abs_acc_m_s2",
    "max_force_N",
    "max_flange_force_N",
    "max_creep_force_N",
    "min_wheel_load_ratio",
    "n_steps",
    "dt",
    "newton_iterations",
    "compute_s",
    "compute_cpu_s",
    "railquake_version",
)


@dataclass
class CaseInfo(_Dict):
    """One case: coordinates, its state and (when computed) its result's peaks (SI, plus
    ``max_disp_mm``); ``summary`` (Result.summary()) only from :func:`get_case`."""

    id: int
    study_id: int
    idx: int
    batch: int
    model: str
    T_eq: float
    w_s: float
    wave: str
    amplitude_gal: float
    period_s: float
    state: str
    result: dict[str, Any] | None = None
    summary: dict[str, Any] | None = None


def _case_info(c: Case, r: ResultRow | None, with_summary: bool = False) -> CaseInfo:
    res = None
    if r is not None:
        res = {k: getattr(r, k) for k in RESULT_FIELDS}
        res["max_disp_mm"] = r.max_disp_m * 1e3
    return CaseInfo(
        c.id,
        c.study_id,
        c.idx,
        c.batch,
        c.model,
        c.T_eq,
        c.w_s,
        c.wave,
        c.amplitude_gal,
        c.period_s,
        "pending" if r is None else "done",
        res,
        full_summary(r) if (with_summary and r is not None) else None,
    )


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

    ``status``: a result status (ok, wheel_unloaded, derailed, diverged) or ``pending``.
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
    if T_eq is not None:
        q = q.where(_near(Case.T_eq, T_eq))
    if w_s is not None:
        q = q.where(_near(Case.w_s, w_s))
    if wave is not None:
        q = q.where(Case.wave == wave)
    if amplitude is not None:
        q = q.where(_near(Case.amplitude_gal, amplitude))
    if period is not None:
        q = q.where(_near(Case.period_s, period))
    if status == "pending":
        q = q.where(ResultRow.case_id.is_(None))
    elif status is not None:
        q = q.where(ResultRow.status == status)
    total = session.scalar(select(func.count()).select_from(q.subquery())) or 0
    rows = session.execute(q.order_by(Case.idx).offset(offset).limit(limit)).all()
    return [_case_info(c, r) for c, r in rows], int(total)


def get_case(session: Session, owner: str, study_id: int, case_id: int) -> CaseInfo:
    """One case with its full result summary."""
    get_owned_study(session, owner, study_id)
    c = session.get(Case, case_id)
    if c is None or c.study_id != study_id:
        raise NotFound(f"case {case_id}: not found in study {study_id}")
    return _case_info(c, session.get(ResultRow, case_id), with_summary=True)


# ----------------------------------------------------------------------------- CSV
CSV_COLUMNS = (
    "case_id",
    "model",
    "T_eq_s",
    "w_s_kN_m",
    "wave",
    "amplitude_gal",
    "period_s",
    "status",
    "wheel_unloaded",
    "max_disp_mm",
    "residual_disp_mm",
    "max_abs_acc_m_s2",
    "max_force_kN",
    "max_flange_force_kN",
    "max_creep_force_kN",
    "min_wheel_load_ratio",
    "n_steps",
    "dt_s",
    "compute_s",
)


def _scale(v: float | None, k: float) -> float | None:
    return None if v is None else v * k


def write_cases_csv(session: Session, owner: str, study_id: int, fh: TextIO) -> int:
    """Write one row per case (coordinates, outcome, peaks in mm / kN) to ``fh``; return rows."""
    get_owned_study(session, owner, study_id)
    w = csv.writer(fh)
    w.writerow(CSV_COLUMNS)
    q = (
        select(Case, ResultRow)
        .outerjoin(ResultRow, ResultRow.case_id == Case.id)
        .where(Case.study_id == study_id)
        .order_by(Case.idx)
        .execution_options(yield_per=2000)
    )
    n = 0
    for c, r in session.execute(q):
        row: list[Any] = [c.id, c.model, c.T_eq, c.w_s, c.wave, c.amplitude_gal, c.period_s]
        if r is None:
            row += ["pending"] + [""] * (len(CSV_COLUMNS) - len(row) - 1)
        else:
            row += [
                r.status,
                int(r.wheel_unloaded),
                r.max_disp_m * 1e3,
                _scale(r.residual_disp_m, 1e3),
                r.max_abs_acc_m_s2,
                _scale(r.max_force_N, 1e-3),
                _scale(r.max_flange_force_N, 1e-3),
                _scale(r.max_creep_force_N, 1e-3),
                r.min_wheel_load_ratio,
                r.n_steps,
                r.dt,
                r.compute_s,
            ]
        w.writerow(["" if v is None else v for v in row])
        n += 1
    return n


def _write_csv(path: Path, header: list[str], rows: Iterable[list[Any]]) -> None:
    """Write ``header`` then ``rows`` to the CSV file ``path`` (replacing it)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def _spectra_rows(sp: list[SpectrumSeries]) -> Iterable[list[Any]]:
    """The rows of spectra.csv: one per series and input period."""
    for s in sp:
        for per, d, st in zip(s.periods_s, s.max_disp_mm, s.status, strict=True):
            yield [
                s.model,
                s.T_eq,
                s.w_s,
                s.amplitude_gal,
                per,
                "" if d is None else d,
                st or "pending",
            ]


def _correlation_rows(cg: list[CorrelationGrid]) -> Iterable[list[Any]]:
    """The rows of correlation.csv: one per amplitude and (T_eq, w_s) cell."""
    for g in cg:
        for i, T in enumerate(g.T_eq):
            for j, ws in enumerate(g.w_s):
                r = g.r[i][j]
                yield [
                    g.amplitude_gal,
                    T,
                    ws,
                    "" if r is None else r,
                    g.n_points[i][j],
                    g.n_excluded[i][j],
                    g.n_pending[i][j],
                ]


def _ratio_rows(rg: list[RatioGrid]) -> Iterable[list[Any]]:
    """The rows of ratios.csv: one per motion and (T_eq, w_s) cell."""
    for rgrid in rg:
        for i, T in enumerate(rgrid.T_eq):
            for j, ws in enumerate(rgrid.w_s):
                vals = [
                    rgrid.ratio[i][j],
                    rgrid.simplified_mm[i][j],
                    rgrid.detailed_mm[i][j],
                    rgrid.simplified_status[i][j],
                    rgrid.detailed_status[i][j],
                ]
                yield [rgrid.wave, T, ws] + ["" if v is None else v for v in vals]


def export_csv(session: Session, owner: str, study_id: int, out_dir: str | Path) -> list[Path]:
    """Write cases.csv, spectra.csv, correlation.csv and ratios.csv into ``out_dir``; return the
    files written (correlation/ratios only when the study has them)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    p = out / "cases.csv"
    with p.open("w", newline="") as fh:
        write_cases_csv(session, owner, study_id, fh)
    files.append(p)
    sp = spectra(session, owner, study_id)
    if sp:
        p = out / "spectra.csv"
        header = [
            "model",
            "T_eq_s",
            "w_s_kN_m",
            "amplitude_gal",
            "period_s",
            "max_disp_mm",
            "status",
        ]
        _write_csv(p, header, _spectra_rows(sp))
        files.append(p)
    cg = correlation_grid(session, owner, study_id)
    if cg:
        p = out / "correlation.csv"
        header = ["amplitude_gal", "T_eq_s", "w_s_kN_m", "r", "n_points", "n_excluded", "n_pending"]
        _write_csv(p, header, _correlation_rows(cg))
        files.append(p)
    rg = ratio_grid(session, owner, study_id)
    if rg:
        p = out / "ratios.csv"
        header = [
            "wave",
            "T_eq_s",
            "w_s_kN_m",
            "ratio",
            "simplified_mm",
            "detailed_mm",
            "simplified_status",
            "detailed_status",
        ]
        _write_csv(p, header, _ratio_rows(rg))
        files.append(p)
    return files


# ----------------------------------------------------------------------------- motions
def store_motion(
    session: Session,
    owner: str,
    name: str,
    samples: Iterable[float] | np.ndarray,
    dt: float,
    units: str = "gal",
    kind: str = "record",
    source_format: str | None = None,
    meta: dict[str, Any] | None = None,
    dtype: str = "<f8",
) -> MotionRow:
    """Store a motion (samples in ``units``: gal, m/s2 or g; ``dt`` s) as a little-endian blob;
    flush (the caller commits) and return the row (its ``id`` is set)."""
    from solver.units import acc_factor

    acc_factor(units)  # ValueError for an unknown unit
    if dtype not in ("<f8", "<f4"):
        raise ValueError(f"dtype: {dtype!r}; allowed: <f8, <f4")
    arr = np.ascontiguousarray(np.asarray(samples, dtype=np.float64).ravel().astype(dtype))
    if arr.size < 2:
        raise ValueError(f"samples: {arr.size} values; at least 2 are required")
    if not np.all(np.isfinite(arr)):
        raise ValueError("samples: values must be finite numbers")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: {dt!r} s; must be a finite number > 0 s")
    blob = arr.tobytes()
    row = MotionRow(
        owner=owner,
        name=name,
        kind=kind,
        dt=float(dt),
        n=int(arr.size),
        dtype=dtype,
        samples=blob,
        units=units,
        source_format=source_format,
        sha256=hashlib.sha256(blob).hexdigest(),
        meta=_clean(meta or {}),
    )
    session.add(row)
    session.flush()
    return row


def get_motion(session: Session, owner: str, motion_id: int) -> MotionRow:
    """The stored motion ``motion_id`` of ``owner``, or :class:`NotFound`."""
    return get_owned(session, MotionRow, motion_id, owner, "motion")


def list_motions(
    session: Session, owner: str, offset: int = 0, limit: int = 50
) -> tuple[list[MotionRow], int]:
    """The owner's stored motions, newest first, and their total."""
    total = session.scalar(select(func.count()).where(MotionRow.owner == owner)) or 0
    rows = session.scalars(
        select(MotionRow)
        .where(MotionRow.owner == owner)
        .order_by(MotionRow.id.desc())
        .offset(offset)
        .limit(limit)
    )
    return list(rows), int(total)


def load_motion(session: Session, owner: str, motion_id: int) -> Any:
    """A stored motion as a solver.Motion (m/s^2)."""
    from worker.batch import motion_from_row

    return motion_from_row(get_motion(session, owner, motion_id))
