"""``GET /vehicle/pushover`` and ``/vehicle/cyclic``: the detailed car's static curves (Fig. 5).

They call :func:`solver.static_analysis.pushover` / :func:`~solver.static_analysis.cyclic` (a rigid
structure and a slowly increasing lateral acceleration; seconds of compute). The curves depend on
nothing but the vehicle preset, so each is computed once per process and cached.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from fastapi import APIRouter
from pydantic import BaseModel, Field

from service.api.deps import CurrentOwner
from solver.static_analysis import cyclic as cyclic_analysis
from solver.static_analysis import pushover as pushover_analysis

router = APIRouter(prefix="/vehicle", tags=["vehicle"])

MAX_POINTS = 2000
_cache: dict[str, Any] = {}
_lock = threading.Lock()


class StaticCurveOut(BaseModel):
    """Seismic coefficient (carbody acceleration / g) against lateral displacements relative to
    the rail (mm) of carbody, truck and wheelset; the break points and the wheel unloading."""

    loading: str = Field(description="pushover (incremental wave) or cyclic (incremental sine)")
    status: str
    seismic_coefficient: list[float]
    displacements_mm: dict[str, list[float]]
    wheel_unload_coefficient: float | None = Field(
        None, description="|coefficient| when a wheel load first reaches zero"
    )
    lateral_stopper_coefficient: float | None = None
    vertical_stopper_coefficient: float | None = None
    n_points_full: int
    note: str | None = None


def _num(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _shape(loading: str, curve: Any) -> StaticCurveOut:
    k = np.asarray(curve.coefficient, dtype=float)
    step = max(1, math.ceil(k.size / MAX_POINTS))
    disp = {
        body: (np.asarray(getattr(curve, f"rel_disp_{body}"), dtype=float)[::step] * 1e3).tolist()
        for body in ("carbody", "truck", "wheelset")
    }
    unload = _num(curve.k_unload)
    return StaticCurveOut(
        loading=loading,
        status=str(curve.status),
        seismic_coefficient=k[::step].tolist(),
        displacements_mm=disp,
        wheel_unload_coefficient=unload,
        lateral_stopper_coefficient=_num(curve.k_lateral_stopper),
        vertical_stopper_coefficient=_num(curve.k_vertical_stopper),
        n_points_full=int(k.size),
        note=None if unload is None else f"a wheel load reaches zero at k = {unload:.3f}",
    )


_ANALYSES: dict[str, Callable[[], Any]] = {"pushover": pushover_analysis, "cyclic": cyclic_analysis}


def _curve(loading: str) -> StaticCurveOut:
    with _lock:
        if loading not in _cache:
            _cache[loading] = _shape(loading, _ANALYSES[loading]())
    return _cache[loading]


@router.get("/pushover", response_model=StaticCurveOut)
def pushover(owner: CurrentOwner) -> StaticCurveOut:
    """Pushover curve of the default car (the paper's Fig. 5a; computed once, a few seconds)."""
    return _curve("pushover")


@router.get("/cyclic", response_model=StaticCurveOut)
def cyclic(owner: CurrentOwner) -> StaticCurveOut:
    """Cyclic-loading curve of the default car (the paper's Fig. 5b; computed once)."""
    return _curve("cyclic")
