"""``GET /vehicle/pushover`` and ``/vehicle/cyclic``: the detailed car's static curves (Fig. 5).

They call :func:`solver.static_analysis.pushover` / :func:`~solver.static_analysis.cyclic` (a rigid
structure and a slowly increasing lateral acceleration; seconds of compute). The curves depend on
nothing but the vehicle preset, so each is computed once per process and cached. When the installed
railquake has no detailed model the endpoints answer 503 saying so.
"""

from __future__ import annotations

import importlib
import math
import threading
from typing import Any

import numpy as np
from fastapi import APIRouter, HTTPException, status
from pydantic import BaseModel, Field

from service.api.deps import CurrentOwner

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


def _module() -> Any:
    try:
        return importlib.import_module("solver.static_analysis")
    except ImportError as exc:
        raise HTTPException(
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
            detail=(
                "the vehicle's static analyses are not available: this railquake build has no "
                f"detailed vehicle model (solver.static_analysis: {exc})"
            ),
        ) from None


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


def _curve(loading: str) -> StaticCurveOut:
    module = _module()
    with _lock:
        if loading not in _cache:
            fn = getattr(module, loading, None)
            if fn is None:
                raise HTTPException(
                    status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
                    detail=f"solver.static_analysis has no {loading}() in this build",
                )
            _cache[loading] = _shape(loading, fn())
    return _cache[loading]


RESPONSES: dict[int | str, dict[str, Any]] = {
    503: {"description": "the detailed vehicle model is not available"}
}


@router.get("/pushover", response_model=StaticCurveOut, responses=RESPONSES)
def pushover(owner: CurrentOwner) -> StaticCurveOut:
    """Pushover curve of the default car (the paper's Fig. 5a; computed once, a few seconds)."""
    return _curve("pushover")


@router.get("/cyclic", response_model=StaticCurveOut, responses=RESPONSES)
def cyclic(owner: CurrentOwner) -> StaticCurveOut:
    """Cyclic-loading curve of the default car (the paper's Fig. 5b; computed once)."""
    return _curve("cyclic")
