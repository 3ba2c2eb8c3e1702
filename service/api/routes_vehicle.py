"""``GET /vehicle/pushover``: the detailed vehicle's pushover curve (the paper's Fig. 5a).

It calls ``solver.pushover`` (the detailed model's static analyses); until that module exists in
the installed railquake the endpoint answers 503 saying so. The curve depends on nothing but the
vehicle preset, so it is computed once per process and cached.
"""

from __future__ import annotations

import importlib
import threading
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, status
from pydantic import BaseModel, Field

from service.api.deps import CurrentOwner

router = APIRouter(prefix="/vehicle", tags=["vehicle"])

_cache: dict[str, Any] = {}
_lock = threading.Lock()


class Pushover(BaseModel):
    """Seismic coefficient (carbody acceleration / g) against lateral displacements (mm)."""

    vehicle: str
    seismic_coefficient: list[float]
    displacements_mm: dict[str, list[float]] = Field(
        description="lateral displacement relative to the rail per body (carbody, truck, ...), mm"
    )
    wheel_unload_coefficient: float | None = Field(
        None, description="seismic coefficient at which a wheel load first reaches zero"
    )
    note: str | None = None


def _pushover_module() -> Any:
    try:
        return importlib.import_module("solver.pushover")
    except ModuleNotFoundError as exc:
        if exc.name not in ("solver.pushover", "solver"):
            raise
        raise HTTPException(
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
            detail=(
                "the vehicle pushover analysis is not available: this railquake build has no "
                "detailed vehicle model (solver.pushover) yet"
            ),
        ) from None


def _to_curve(vehicle: str, raw: Any) -> Pushover:
    """Shape what ``solver.pushover`` returns (SI units) into the answer (mm)."""
    import numpy as np

    def get(name: str) -> Any:
        if isinstance(raw, dict):
            return raw.get(name)
        return getattr(raw, name, None)

    k = get("seismic_coefficient")
    if k is None:
        k = get("k")
    disps = get("displacements_m") or get("displacements") or {}
    if k is None or not disps:
        raise HTTPException(
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
            detail="solver.pushover returned no curve (seismic_coefficient / displacements_m)",
        )
    k_list = np.asarray(k, dtype=float)
    step = max(1, k_list.size // 2000)  # a curve of at most ~2,000 points
    disp_mm = {
        str(name): (np.asarray(v, dtype=float)[::step] * 1e3).tolist() for name, v in disps.items()
    }
    unload = get("wheel_unload_coefficient")
    return Pushover(
        vehicle=vehicle,
        seismic_coefficient=k_list[::step].tolist(),
        displacements_mm=disp_mm,
        wheel_unload_coefficient=None if unload is None else float(unload),
        note=None if unload is None else f"a wheel load reaches zero at k = {float(unload):.3f}",
    )


@router.get(
    "/pushover",
    response_model=Pushover,
    responses={503: {"description": "the detailed vehicle model is not available"}},
)
def pushover(
    owner: CurrentOwner,
    vehicle: Annotated[str, Query(max_length=64, description="vehicle preset name")] = "default",
) -> Pushover:
    """The vehicle's pushover curve (rigid structure, slowly increasing lateral acceleration)."""
    module = _pushover_module()
    with _lock:
        if vehicle not in _cache:
            fn = getattr(module, "pushover", None)
            if fn is None:
                raise HTTPException(
                    status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
                    detail="solver.pushover has no pushover() function",
                )
            try:
                raw = fn() if vehicle == "default" else fn(vehicle=vehicle)
            except (ValueError, KeyError) as exc:
                raise HTTPException(status_code=422, detail=str(exc)) from None
            _cache[vehicle] = _to_curve(vehicle, raw)
    return _cache[vehicle]
