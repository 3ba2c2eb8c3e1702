"""Study metrics (paper Figs. 6 and 8): displacement response spectra, correlation, ratios."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.motion import Motion
from solver.result import Result
from solver.structure import Structure


@dataclass(frozen=True)
class DisplacementSpectrum:
    """Peak |structure displacement| (m) against input period (s) for one structure.

    ``status`` holds each run's outcome so that truncated runs are never averaged silently.
    """

    periods: np.ndarray
    max_disp_m: np.ndarray
    status: tuple[str, ...]

    @property
    def max_disp_mm(self) -> np.ndarray:
        """Peaks in mm."""
        return self.max_disp_m * 1e3


def response_spectrum(
    structure: Structure,
    motions: Sequence[Motion],
    run: Callable[..., Result] | None = None,
    **kwargs: Any,
) -> DisplacementSpectrum:
    """Run ``run`` (default: the simplified model) for each sine motion of one amplitude.

    Each motion must carry ``meta["period"]`` (s). Returns peaks (m) sorted by period.
    """
    if run is None:
        from solver.simplified import run_simplified

        run = run_simplified
    if not motions:
        raise ValueError("motions: empty; give at least one sine motion")
    periods = []
    for m in motions:
        if "period" not in m.meta:
            raise ValueError(f"motions: {m.name!r} has no meta['period'] (s); use sine motions")
        periods.append(float(m.meta["period"]))
    results = [run(structure, m, **kwargs) for m in motions]
    order = np.argsort(periods)
    return DisplacementSpectrum(
        np.asarray(periods)[order],
        np.array([results[i].max_disp_m for i in order]),
        tuple(results[i].status for i in order),
    )


def correlation(a: Any, b: Any) -> float:
    """Pearson correlation coefficient of two spectra (same length >= 2, any unit).

    Returns NaN when either spectrum is constant (the coefficient is undefined).
    """
    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    if x.size != y.size:
        raise ValueError(f"spectra: lengths differ ({x.size} vs {y.size})")
    if x.size < 2:
        raise ValueError("spectra: at least 2 points are needed for a correlation")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("spectra: values must be finite")
    xd = x - x.mean()
    yd = y - y.mean()
    den = float(np.sqrt(np.dot(xd, xd) * np.dot(yd, yd)))
    if den == 0.0:
        return float("nan")
    return float(np.dot(xd, yd) / den)


def ratio(simplified_peak: Any, detailed_peak: Any) -> Any:
    """Displacement ratio: peak simplified / peak detailed (dimensionless, elementwise).

    A zero detailed peak gives NaN rather than infinity.
    """
    s = np.asarray(simplified_peak, dtype=np.float64)
    d = np.asarray(detailed_peak, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(d > 0, s / np.where(d > 0, d, 1.0), np.nan)
    return float(r) if r.ndim == 0 else r
