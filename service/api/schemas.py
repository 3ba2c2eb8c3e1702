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
    """A study's state: ``progress`` is results stored / cases (0..1)."""

    id: int
    name: str
    status: str
    n_cases: int
    n_done: int
    progress: float
    executor: str | None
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
    """Status, counts, timings, provenance and the resolved definition of a study."""

    counts: dict[str, int] = Field(
        description="cases by outcome: pending, ok, wheel_unloaded, derailed, diverged"
    )
    n_batches: int
    est_compute_s: float
    error: str | None
    railquake_version: str
    definition_hash: str
    definition: dict[str, Any]
    axes: Axes


class Grid(BaseModel):
    """Values on the T_eq × w_s grid: ``values[i][j]`` for ``T_eq[i]``, ``w_s[j]``; null when
    not available (missing results or an undefined coefficient)."""

    values: list[list[float | None]]
    n_included: int | None = Field(None, description="results included")
    n_excluded: int | None = Field(
        None, description="results left out (derailed or diverged, i.e. truncated runs)"
    )


class CorrelationGrid(Grid):
    """Correlation of the detailed and simplified displacement spectra at one amplitude."""

    amplitude_gal: float


class CorrelationAnswer(BaseModel):
    """``GET /studies/{id}/correlation``: one grid per sine amplitude (the paper's Fig. 6b)."""

    T_eq: list[float]
    w_s: list[float]
    grids: list[CorrelationGrid]


class RatioGrid(Grid):
    """Peak simplified / peak detailed displacement for one design motion or record."""

    motion: str


class RatioAnswer(BaseModel):
    """``GET /studies/{id}/ratios``: one grid per motion (the paper's Fig. 8)."""

    T_eq: list[float]
    w_s: list[float]
    grids: list[RatioGrid]


class SpectrumSeries(BaseModel):
    """Peak structure displacement (mm) against sine input period (s) for one model/structure."""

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
