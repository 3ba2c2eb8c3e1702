"""Static analyses of the detailed vehicle (docs/architecture.md §4.4, the paper's §3.1 and Fig. 5).

The car stands on a rigid structure (k_hy = 10, T_eq = 0.001 s, linear). Inside the flange gap
the only lateral wheel-rail force is velocity-dependent creep, so both analyses are slow
dynamic runs of the detailed model:

* :func:`pushover` — a slowly increasing ground acceleration (incremental wave);
* :func:`cyclic` — an incremental sinusoid (period 20 s) whose amplitude grows linearly.

Both report the seismic coefficient (carbody absolute lateral acceleration / g) against the
lateral displacements of the carbody, the front truck and its first wheelset relative to the
rail, and the coefficient at which a wheel load first reaches zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solver import detailed
from solver.result import DetailedResult
from solver.structure import Structure
from solver.units import G
from solver.vehicle import Vehicle

#: the rigid structure of the paper's static analyses
RIGID = Structure(T_eq=0.001, w_s=100.0, k_hy=10.0, k_hmax=10.0, hysteresis="linear")


@dataclass
class StaticCurve:
    """Seismic coefficient against relative lateral displacements (m), as time series.

    ``coefficient`` is signed (carbody absolute acceleration / g; the car is pushed towards
    -y for a positive coefficient, so displacements are reported with the sign that makes
    them grow with the coefficient). ``k_unload``: |coefficient| when a wheel load first
    reached zero (NaN if never); for :func:`cyclic` also per side (``k_unload_pos`` /
    ``k_unload_neg``). ``k_lateral_stopper`` / ``k_vertical_stopper``: |coefficient| at the
    first contact of the lateral and the vertical (bolster) stoppers (the two break points).
    """

    t: np.ndarray
    coefficient: np.ndarray
    ground_coefficient: np.ndarray
    rel_disp_carbody: np.ndarray
    rel_disp_truck: np.ndarray
    rel_disp_wheelset: np.ndarray
    min_wheel_load_ratio: np.ndarray
    k_unload: float
    t_unload: float
    k_lateral_stopper: float
    k_vertical_stopper: float
    k_unload_pos: float = math.nan
    k_unload_neg: float = math.nan
    status: str = "ok"


def _first(mask: np.ndarray) -> int:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else -1


def _run(
    vehicle: Vehicle | None,
    ag: np.ndarray,
    dt: float,
    keep_on_track: bool,
    stop_on_unload: bool,
) -> tuple[DetailedResult, dict[str, np.ndarray]]:
    """The recorded detailed run of the car on :data:`RIGID` under ``ag`` (m/s^2, step dt s):
    the result and its history."""
    vehicle = Vehicle.shinkansen() if vehicle is None else vehicle
    if not isinstance(vehicle, Vehicle):
        raise ValueError("vehicle: expected a solver.Vehicle or None")
    model = detailed.assemble(vehicle, RIGID, keep_on_track=keep_on_track)
    prep = detailed.prepare(model, dt)
    res = detailed.simulate(prep, ag, record=True, stop_on_unload=stop_on_unload)
    if res.history is None:  # pragma: no cover - record=True always returns a history
        raise RuntimeError("the detailed run returned no history")
    return res, res.history


def _curve(
    res: DetailedResult, h: dict[str, np.ndarray], ag: np.ndarray, sign: float
) -> StaticCurve:
    n = h["t"].size
    k = sign * h["acc_carbody_abs"] / G
    kg = sign * ag[:n] / G
    qmin = h["min_wheel_load_ratio"]
    i0 = _first(qmin <= 0.0)
    il = _first(np.abs(h["lateral_stopper_force"]) > 0.0)
    iv = _first(np.abs(h["vertical_stopper_force"]) > 0.0)

    def at(i: int) -> float:
        return float(abs(k[i])) if i >= 0 else math.nan

    return StaticCurve(
        t=h["t"],
        coefficient=k,
        ground_coefficient=kg,
        rel_disp_carbody=-sign * h["rel_disp_carbody"],
        rel_disp_truck=-sign * h["rel_disp_truck"],
        rel_disp_wheelset=-sign * h["rel_disp_wheelset"],
        min_wheel_load_ratio=qmin,
        k_unload=at(i0),
        t_unload=float(h["t"][i0]) if i0 >= 0 else math.nan,
        k_lateral_stopper=at(il),
        k_vertical_stopper=at(iv),
        status=res.status,
    )


def pushover(
    vehicle: Vehicle | None = None,
    rate: float = 0.01,
    max_coefficient: float = 0.8,
    dt: float = detailed.DEFAULT_DT,
    keep_on_track: bool = False,
) -> StaticCurve:
    """Pushover: ground acceleration increasing at ``rate`` g/s up to ``max_coefficient`` g.

    The rate starts with a 2 s cosine ramp (no jolt). The run stops when a wheel load reaches
    zero (unless ``keep_on_track``). ``dt`` in s.
    """
    if not (math.isfinite(rate) and 0 < rate <= 0.1):
        raise ValueError(f"rate: {rate!r} g/s; allowed (0, 0.1] g/s (quasi-static)")
    if not (math.isfinite(max_coefficient) and 0 < max_coefficient <= 2):
        raise ValueError(f"max_coefficient: {max_coefficient!r}; allowed (0, 2]")
    t_end = max_coefficient / rate + 1.0
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    tr = 2.0
    ramp = np.where(t < tr, 0.5 * (1 - np.cos(np.pi * t / tr)), 1.0)
    rate_t = rate * ramp
    kg = np.cumsum(rate_t) * dt
    kg = np.minimum(kg, max_coefficient)
    ag = kg * G
    res, h = _run(vehicle, ag, dt, keep_on_track, stop_on_unload=not keep_on_track)
    return _curve(res, h, ag, 1.0)


def cyclic(
    vehicle: Vehicle | None = None,
    period: float = 20.0,
    max_coefficient: float = 0.75,
    cycles: int = 8,
    dt: float = detailed.DEFAULT_DT,
    keep_on_track: bool = True,
) -> StaticCurve:
    """Cyclic loading: ground acc A(t) sin(2 pi t / period), A growing linearly to
    ``max_coefficient`` g over ``cycles`` cycles (``period`` s).

    By default the wheels are held to the rails (``keep_on_track``) so the run can continue
    past the first wheel unloading and show it on both sides.
    """
    if not (math.isfinite(period) and period >= 2.0):
        raise ValueError(f"period: {period!r} s; allowed >= 2 s (quasi-static)")
    if not (math.isfinite(max_coefficient) and 0 < max_coefficient <= 2):
        raise ValueError(f"max_coefficient: {max_coefficient!r}; allowed (0, 2]")
    if int(cycles) != cycles or cycles < 1:
        raise ValueError(f"cycles: {cycles!r}; must be an integer >= 1")
    t_end = cycles * period
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    ag = max_coefficient * G * (t / t_end) * np.sin(2 * np.pi * t / period)
    res, h = _run(vehicle, ag, dt, keep_on_track, stop_on_unload=False)
    curve = _curve(res, h, ag, 1.0)
    left = np.min(np.vstack([h[f"wheel_load_ratio_{i}"] for i in (0, 2, 4, 6)]), axis=0)
    right = np.min(np.vstack([h[f"wheel_load_ratio_{i}"] for i in (1, 3, 5, 7)]), axis=0)
    k = curve.coefficient
    il, ir = _first(left <= 0.0), _first(right <= 0.0)
    kl = float(abs(k[il])) if il >= 0 else math.nan
    kr = float(abs(k[ir])) if ir >= 0 else math.nan
    # positive coefficient pushes the car towards -y: the left wheels unload
    curve.k_unload_pos = kl
    curve.k_unload_neg = kr
    return curve
