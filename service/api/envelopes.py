"""The API's own response wrappers around the store's answer shapes: pages of items, the
grids' envelopes and the answer to a submission. Only the HTTP API uses them; the shapes they
carry are defined once, in the store layer (:mod:`service.store.study_reads`,
:mod:`service.store.result_grids`, :mod:`service.store.case_reads`).
"""

from __future__ import annotations

from pydantic import BaseModel, Field

from service.store.case_reads import CaseInfo
from service.store.models import Study
from service.store.result_grids import CorrelationGrid, RatioGrid, SpectrumSeries
from service.store.study_reads import StudySummary

__all__ = [
    "CasePage",
    "CorrelationAnswer",
    "RatioAnswer",
    "SpectraAnswer",
    "StudyCreated",
    "StudyPage",
]


class StudyCreated(BaseModel):
    """The answer to ``POST /studies``: the new study's id and size."""

    id: int
    name: str
    status: str
    n_cases: int
    n_batches: int
    est_compute_s: float = Field(description="estimated compute of the whole study, s")
    executor: str | None

    @classmethod
    def of(cls, study: Study) -> StudyCreated:
        """The answer for a stored study row."""
        return cls(
            id=study.id,
            name=study.name,
            status=study.status,
            n_cases=study.n_cases,
            n_batches=study.n_batches,
            est_compute_s=study.est_compute_s,
            executor=study.executor,
        )


class StudyPage(BaseModel):
    """One page of the caller's studies, newest first."""

    items: list[StudySummary]
    total: int
    limit: int
    offset: int


class CasePage(BaseModel):
    """One page of a study's cases in expansion order."""

    items: list[CaseInfo]
    total: int
    limit: int
    offset: int


class SpectraAnswer(BaseModel):
    """``GET /studies/{id}/spectra``: displacement response spectra (the paper's Fig. 6a)."""

    series: list[SpectrumSeries]


class CorrelationAnswer(BaseModel):
    """``GET /studies/{id}/correlation``: one grid per sine amplitude (the paper's Fig. 6b)."""

    grids: list[CorrelationGrid]


class RatioAnswer(BaseModel):
    """``GET /studies/{id}/ratios``: one grid per motion (the paper's Fig. 8)."""

    grids: list[RatioGrid]
