"""Response bodies of the HTTP API (pydantic). Units at the edges: mm, gal, kN, kN/m, s."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field


class StudyCreated(BaseModel):
    """The answer to ``POST /studies``: the new study's id and size."""

    id: int
    name: str
    status: str
    n_cases: int
    n_batches: int
    est_compute_s: float = Field(description="estimated compute of the whole study, s")
    executor: str | None


class StudySummary(BaseModel):
    """A study's state: ``progress`` is results stored / cases (0..1); times in s."""

    id: int
    name: str
    status: str = Field(description="queued, running, done, cancelled or failed")
    n_cases: int
    n_results: int = Field(description="results stored")
    progress: float
    n_batches: int
    est_compute_s: float = Field(description="estimated compute of the whole study, s")
    executor: str | None
    error: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    elapsed_s: float | None = Field(description="finished (or now) minus started, s")


class StudyPage(BaseModel):
    """One page of the caller's studies, newest first."""

    items: list[StudySummary]
    total: int
    limit: int
    offset: int


class Axes(BaseModel):
    """The coordinates of a study's cases: what the result queries can be asked about."""

    models: list[str]
    T_eq: list[float] = Field(description="s")
    w_s: list[float] = Field(description="kN/m")
    amplitudes_gal: list[float] = Field(description="sine amplitudes, gal")
    periods_s: list[float] = Field(description="sine input periods, s")
    motions: list[str] = Field(description="wave keys of the design motions and records")


class StudyDetail(StudySummary):
    """Status, counts by outcome, timings, provenance and the resolved definition of a study."""

    railquake_version: str
    definition_hash: str
    outcomes: dict[str, dict[str, int]] = Field(
        description="per model: ok, wheel_unloaded, derailed, diverged, pending, total"
    )
    definition: dict[str, Any]
    axes: Axes


class CorrelationGrid(BaseModel):
    """Pearson correlation of the detailed and simplified displacement spectra at one amplitude:
    ``r[i][j]`` for ``T_eq[i]`` (s), ``w_s[j]`` (kN/m); null where undefined. ``n_points`` periods
    used, ``n_excluded`` left out (a run stopped early), ``n_pending`` not computed yet."""

    amplitude_gal: float
    T_eq: list[float]
    w_s: list[float]
    r: list[list[float | None]]
    n_points: list[list[int]]
    n_excluded: list[list[int]]
    n_pending: list[list[int]]


class CorrelationAnswer(BaseModel):
    """``GET /studies/{id}/correlation``: one grid per sine amplitude (the paper's Fig. 6b)."""

    grids: list[CorrelationGrid]


class RatioGrid(BaseModel):
    """Peak simplified / peak detailed displacement for one design motion or record:
    ``ratio[i][j]`` for ``T_eq[i]`` (s), ``w_s[j]`` (kN/m), null when either run stopped early
    or is not computed; the peaks (mm) and both statuses."""

    wave: str
    T_eq: list[float]
    w_s: list[float]
    ratio: list[list[float | None]]
    simplified_mm: list[list[float | None]]
    detailed_mm: list[list[float | None]]
    simplified_status: list[list[str | None]]
    detailed_status: list[list[str | None]]


class RatioAnswer(BaseModel):
    """``GET /studies/{id}/ratios``: one grid per motion (the paper's Fig. 8)."""

    grids: list[RatioGrid]


class SpectrumSeries(BaseModel):
    """Peak structure displacement (mm) against sine input period (s) for one model/structure;
    null (status null) where not computed yet."""

    model: str
    T_eq: float
    w_s: float
    amplitude_gal: float
    periods_s: list[float]
    max_disp_mm: list[float | None]
    status: list[str | None]


class SpectraAnswer(BaseModel):
    """``GET /studies/{id}/spectra``: displacement response spectra (the paper's Fig. 6a)."""

    series: list[SpectrumSeries]


class CaseOut(BaseModel):
    """A case's coordinates and, when computed, its peaks and outcome (mm, gal, kN)."""

    id: int
    idx: int = Field(description="position in the study's expansion order")
    model: str
    T_eq: float
    w_s: float
    wave: str
    amplitude_gal: float
    period_s: float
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


class CaseDetail(CaseOut):
    """A case with the stored result summary (SI units, the solver's names)."""

    summary: dict[str, Any] | None = None


class CasePage(BaseModel):
    """One page of a study's cases in expansion order."""

    items: list[CaseOut]
    total: int
    limit: int
    offset: int


class HistorySeries(BaseModel):
    """One recorded time history: its unit and values at ``t_s``."""

    unit: str
    values: list[float | None]


class HistoryAnswer(BaseModel):
    """``GET .../cases/{case_id}/history``: time histories recomputed on demand (Fig. 7)."""

    case_id: int
    model: str
    status: str
    dt_s: float
    n_points_full: int = Field(description="points the solver recorded")
    n_points: int = Field(description="points returned (decimated to the bound)")
    t_s: list[float]
    series: dict[str, HistorySeries]
