"""Time histories of one case, recomputed on demand (``GET .../cases/{case_id}/history``, the
paper's Fig. 7): the recorded series of a :class:`solver.Result` in edge units (mm, mm/s, gal,
kN), decimated by a constant stride. Only the API serves them (the store keeps peaks only).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, Field

from service.store.case_reads import CaseInfo
from solver.result import Result

__all__ = ["HistoryAnswer", "HistorySeries", "history_answer"]


class HistorySeries(BaseModel):
    """One recorded time history: its unit and values at ``t_s``."""

    unit: str
    values: list[float | None]


class HistoryAnswer(BaseModel):
    """``GET .../cases/{case_id}/history``: time histories recomputed on demand (Fig. 7)."""

    case_id: int
    model: str
    status: str
    dt_s: float = Field(description="interval of the returned points, s")
    n_points_full: int = Field(description="points the solver recorded")
    n_points: int = Field(description="points returned (decimated to the bound)")
    t_s: list[float]
    series: dict[str, HistorySeries]


#: recorded history name part -> (unit, factor from SI)
HISTORY_UNITS = (
    ("acc", "gal", 100.0),
    ("disp", "mm", 1e3),
    ("vel", "mm/s", 1e3),
    ("force", "kN", 1e-3),
)


def _unit(name: str) -> tuple[str, float]:
    """(unit, factor from SI) of the history ``name``: ``-`` for ratios, ``SI`` when unknown."""
    low = name.lower()
    if "ratio" in low:
        return "-", 1.0
    for key, unit, factor in HISTORY_UNITS:
        if key in low:
            return unit, factor
    return "SI", 1.0


def history_answer(case: CaseInfo, result: Result, max_points: int) -> HistoryAnswer:
    """The recorded histories of a recomputed ``result`` of ``case``, in edge units, every
    ``ceil(n / max_points)``-th point (at most ``max_points``); per-wheel matrices left out."""
    hist = result.history or {}
    t = np.asarray(hist.get("t", []), dtype=float)
    n_full = int(t.size)
    step = max(1, math.ceil(n_full / max_points)) if n_full else 1
    series: dict[str, HistorySeries] = {}
    for name, values in hist.items():
        arr = np.asarray(values, dtype=float)
        if name == "t" or arr.ndim != 1 or arr.size != n_full:
            continue  # the time axis, per-wheel matrices and the like
        unit, factor = _unit(name)
        vals = (arr[::step] * factor).tolist()
        series[name] = HistorySeries(
            unit=unit, values=[v if math.isfinite(v) else None for v in vals]
        )
    return HistoryAnswer(
        case_id=case.id,
        model=case.model,
        status=result.status,
        dt_s=float(result.dt) * step,
        n_points_full=n_full,
        n_points=int(t[::step].size),
        t_s=t[::step].tolist(),
        series=series,
    )
