"""The participating train-mass fraction alpha* (issue 13): a train action model for design.

The seismic standard loads the train as a rigid mass. This module answers the designer's
question one step further: what fraction alpha of the train's mass M_t, added to the structure
as rigid mass, makes the simplified model reproduce the peak structure displacement of the
detailed (interaction) model?

The simplified model of :func:`solver.simplified.run_simplified` with
``train_mass_fraction=alpha`` integrates

    (M_s + alpha M_t) u'' + c u' + f(u) = -(M_s + alpha M_t) a_g(t)

with the skeleton of f (K1, P_y, P_m and the hysteresis parameters) and the dashpot
c = 2 zeta (2 pi / T_eq)(M_s + M_t) held as defined from T_eq with 100 % train
(:class:`~solver.structure.Structure`, as the paper defines them): only the participating mass
changes (so the model's own period and damping ratio move with alpha; that is the point: the
skeleton is the designed structure's). :func:`alpha_star` solves

    F(alpha) = peak(alpha) / target - 1 = 0,   alpha in [0, alpha_max],

where peak(alpha) = max |u| (m) and ``target`` is the detailed model's peak (m). alpha is
dimensionless (0: the bare structure, 1: the whole train, as the standard does); masses are in
kg, displacements in m, the ground acceleration in m/s^2, times in s.

The search (:func:`search`, over any callable peak(alpha), so that it can be checked on
synthetic functions):

1. **Scan** a fixed grid on [0, alpha_max] (:func:`grid`: 0, 0.15, 0.3, 0.5, 0.75, 1, 1.5, 2
   for alpha_max = 2, scaled to other bounds, with 0.3 and 1 always on it when in range).
2. **Probe** every interior grid point where |F| has a local minimum without a sign change and
   |F| <= :data:`PROBE_TOL` (1 %: a match might hide between grid points; peak(alpha) is often
   not monotonic near resonance): a safeguarded parabolic search for the minimum of |F| between
   the neighbours, stopped as soon as F changes sign (two roots, bracketed) or the minimum is
   located to :data:`X_TOL`. A minimum with |F| <= ``rel_tol`` that does not cross is a
   (tangent) root; so is a grid end point with |F| <= ``rel_tol`` not next to a sign change.
3. **Refine** every sign change between neighbouring evaluated points by Brent's method
   (:func:`scipy.optimize.brentq` on the cached F: the bracket ends cost nothing; 3.4 runs a
   bracket on average over 99 cases of the Table 1 kind, against 4.4 for an Anderson-Bjorck
   secant) until the bracket is narrower than :data:`X_TOL` = 5e-4 in alpha. There is no
   stop on |F| alone: for heavy decks F' is as small as 0.003 per unit alpha, so |F| < 1e-4
   leaves alpha uncertain by 0.03, and where peak(alpha) wiggles (amplitudes of 1e-4 near
   resonance) a stop on a small |F| with a secant error estimate returned a point that was
   not a root. A refined sign change whose |F| stays above :data:`MATCH_TOL` (1 %, the
   issue's tolerance) is a jump of peak(alpha) (a small change of mass that makes the
   structure yield, say), not a root, and is not reported as one; a jump within 1 % is kept,
   with its residual.

Several roots: ``alpha_star`` is the **smallest**. It is the smallest participating mass that
reproduces the interaction displacement: the least train mass a designer has to put on the
structure, and, unlike the largest, it does not depend on the search bound alpha_max (as long
as it lies inside). The others are named in ``roots``. No root in [0, alpha_max]: status
``"no_root"``, ``alpha_star`` None (never clipped to a bound), ``nearest_alpha`` the evaluated
alpha whose peak is nearest the target (refined by a probe of at most
:data:`MAX_PROBE_NEAREST` runs when it is an interior minimum) and ``residual`` its relative
error.

Diverged simplified runs (a Newton step that did not converge): their peak is unusable and
counts as NaN. A grid point that diverged is left out of the scan (sign changes are looked for
between the neighbouring usable points; its ``grid_ratio`` is NaN, None in ``summary()``); a
refinement that meets one abandons that bracket (no root is reported from it); a probe treats
it as infinitely far from the target. The alphas whose runs diverged are listed in
``diverged``; if nothing usable remains the result is ``"no_root"`` with NaN residual.

Cost: one resampling of the motion; then :func:`solver.simplified.sdof_kernel` directly, once
per distinct alpha (results are cached), with the same ground acceleration, hysteresis
parameters and an empty history buffer: 8 grid runs and typically 3-5 runs per root.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from solver import simplified as sp
from solver.motion import Motion
from solver.structure import Structure

#: alpha tolerance of a refined root and of a probed minimum (dimensionless)
X_TOL = 5e-4
#: a refined sign change is a root only if |peak/target - 1| <= MATCH_TOL there (the issue's 1 %)
MATCH_TOL = 0.01
#: grid points closer than this to the target (relative), without a sign change, are probed
PROBE_TOL = 0.01
#: the grid for alpha_max = 2 (scaled by alpha_max / 2 for other bounds)
BASE_GRID = (0.0, 0.15, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)
#: kernel runs at most per probe of a near miss, and per probe that only refines the nearest
#: alpha of a no-root case (no match within PROBE_TOL there: its alpha is informative only)
MAX_PROBE = 12
MAX_PROBE_NEAREST = 4
#: brentq's relative tolerance: the smallest it accepts (the alpha tolerance is X_TOL)
_RTOL = 4 * float(np.finfo(float).eps)

STATUSES = ("one_root", "several_roots", "no_root")

PeakFunction = Callable[[float], float]
SummaryValue = float | int | str | list[float | None] | None


def _plain(x: float | None) -> float | None:
    """A JSON-ready float: None for None and non-finite values."""
    if x is None or not math.isfinite(x):
        return None
    return float(x)


@dataclass(frozen=True)
class TrainAction:
    """The participating train-mass fraction of one structure x motion (dimensionless alphas).

    Attributes:
        alpha_star: the kept root (the smallest, see the module docstring), None if no root.
        status: ``"one_root"``, ``"several_roots"`` or ``"no_root"``.
        roots: every root found in [0, alpha_max], ascending.
        residual: (simplified - detailed) / detailed peak at ``alpha_star``, or for no_root at
            ``nearest_alpha`` (NaN if every run diverged).
        nearest_alpha: for no_root the evaluated alpha whose simplified peak is nearest the
            target; for a root equal to ``alpha_star``.
        grid: the alphas scanned, ascending; ``grid_ratio``: simplified / detailed peak at each
            (NaN where the run diverged).
        ratio_alpha_1, ratio_alpha_0_3, ratio_alpha_0: simplified / detailed peak at alpha = 1
            (the standard's rigid train), 0.3 and 0 (the bare structure).
        n_runs: simplified runs spent (distinct alphas evaluated).
        diverged: the alphas whose simplified run diverged, ascending.
    """

    alpha_star: float | None
    status: str
    roots: tuple[float, ...]
    residual: float
    nearest_alpha: float
    grid: tuple[float, ...]
    grid_ratio: tuple[float, ...]
    ratio_alpha_1: float
    ratio_alpha_0_3: float
    ratio_alpha_0: float
    n_runs: int
    diverged: tuple[float, ...] = ()

    def summary(self) -> dict[str, SummaryValue]:
        """JSON-ready plain values (non-finite floats as None) under the store's keys."""
        return {
            "alpha_star": _plain(self.alpha_star),
            "alpha_status": self.status,
            "alpha_roots": [_plain(x) for x in self.roots],
            "alpha_residual": _plain(self.residual),
            "alpha_nearest": _plain(self.nearest_alpha),
            "alpha_grid": [_plain(x) for x in self.grid],
            "alpha_grid_ratio": [_plain(x) for x in self.grid_ratio],
            "ratio_alpha_1": _plain(self.ratio_alpha_1),
            "ratio_alpha_0_3": _plain(self.ratio_alpha_0_3),
            "ratio_alpha_0": _plain(self.ratio_alpha_0),
            "alpha_runs": int(self.n_runs),
        }


def grid(alpha_max: float) -> tuple[float, ...]:
    """The scan grid on [0, alpha_max]: :data:`BASE_GRID` scaled by alpha_max / 2, with 0.3 and
    1 added when they are in range (the standard's two choices), ascending."""
    scale = alpha_max / 2.0
    fixed = [a for a in (0.3, 1.0) if a <= alpha_max]
    close = 1e-9 * max(alpha_max, 1.0)
    out: list[float] = list(fixed)
    for a in sorted(a * scale for a in BASE_GRID):
        if all(abs(a - b) > close for b in out):
            out.append(a)
    return tuple(sorted(out))


class _Residual:
    """F(alpha) = peak(alpha) / target - 1, cached (one peak run per distinct alpha), NaN for a
    diverged run (a non-finite peak)."""

    def __init__(self, peak: PeakFunction, target: float) -> None:
        self.peak = peak
        self.target = target
        self.values: dict[float, float] = {}

    def __call__(self, alpha: float) -> float:
        r = self.values.get(alpha)
        if r is None:
            p = float(self.peak(alpha))
            r = p / self.target - 1.0 if math.isfinite(p) else math.nan
            self.values[alpha] = r
        return r

    def usable(self) -> list[tuple[float, float]]:
        """The evaluated (alpha, F) with a usable peak, ascending in alpha."""
        return sorted((a, r) for a, r in self.values.items() if math.isfinite(r))

    def brackets(self, lo: float, hi: float) -> list[tuple[float, float]]:
        """Sign changes between neighbouring usable points in [lo, hi]: (a, b), a < b."""
        pts = [(a, r) for a, r in self.usable() if lo <= a <= hi]
        pairs = zip(pts[:-1], pts[1:], strict=True)
        return [(a, b) for (a, ra), (b, rb) in pairs if ra * rb < 0]


class _Diverged(Exception):
    """A run inside a bracket being refined diverged."""


def _refine(F: _Residual, a: float, b: float) -> float:
    """A root of F in the bracket [a, b] (a < b, F(a) F(b) < 0, both cached) by Brent's method,
    to :data:`X_TOL` in alpha; NaN if a run inside the bracket diverged."""

    def f(alpha: float) -> float:
        r = F(alpha)
        if not math.isfinite(r):
            raise _Diverged
        return r

    try:
        root = brentq(f, a, b, xtol=X_TOL, rtol=_RTOL)
    except _Diverged:
        return math.nan
    return float(root)


def _probe(
    F: _Residual, a: float, x: float, b: float, max_runs: int = MAX_PROBE
) -> tuple[float, float, bool]:
    """Look for the minimum of |F| between a < x < b, where F keeps its sign and |F(x)| is
    below |F(a)| and |F(b)|: safeguarded successive parabolic interpolation (golden section
    when it stalls), stopped when F crosses zero.

    Returns (alpha, F(alpha), crossed): the best alpha found in at most ``max_runs`` runs, or
    the first alpha where F changed sign (then ``crossed`` is true and the sign changes are
    brackets of ``F``).
    """
    sign = 1.0 if F(x) > 0 else -1.0

    def g(alpha: float) -> float:
        r = F(alpha)
        return sign * r if math.isfinite(r) else math.inf

    ga, gx, gb = g(a), g(x), g(b)
    widths = [math.inf, math.inf]
    for _ in range(max_runs):
        if b - a < X_TOL:
            break
        num = (x - a) ** 2 * (gx - gb) - (x - b) ** 2 * (gx - ga)
        den = (x - a) * (gx - gb) - (x - b) * (gx - ga)
        u = x - 0.5 * num / den if den != 0 and math.isfinite(num / den) else x
        if b - a > 0.7 * widths[0] or not (a < u < b):  # stalled: golden section
            u = x + 0.381966 * ((b - x) if b - x > x - a else (a - x))
        step = 0.25 * X_TOL
        if abs(u - x) < step:
            u = x + step if b - x > x - a else x - step
        gu = g(u)
        if gu <= 0:
            return u, F(u), True
        widths = [widths[1], b - a]
        if gu < gx:
            if u < x:
                b, gb = x, gx
            else:
                a, ga = x, gx
            x, gx = u, gu
        elif u < x:
            a, ga = u, gu
        else:
            b, gb = u, gu
    return x, F(x), False


def _probe_candidates(pts: list[tuple[float, float]], tol: float) -> list[int]:
    """Interior indices of ``pts`` where |F| has a local minimum, F keeps its sign on both
    sides and |F| <= tol."""
    out = []
    for i in range(1, len(pts) - 1):
        (_, ra), (_, rx), (_, rb) = pts[i - 1], pts[i], pts[i + 1]
        same_sign = (ra > 0) == (rx > 0) == (rb > 0) and rx != 0
        if same_sign and abs(rx) < abs(ra) and abs(rx) < abs(rb) and abs(rx) <= tol:
            out.append(i)
    return out


def _end_roots(pts: list[tuple[float, float]], rel_tol: float) -> list[float]:
    """Usable points exactly on the target, and the two end points within ``rel_tol`` of it
    that are not next to a sign change."""
    roots = [a for a, r in pts if r == 0.0]
    for i, j in ((0, 1), (len(pts) - 1, len(pts) - 2)):
        if 0 <= j < len(pts) and i != j:
            (a, r), (_, rn) = pts[i], pts[j]
            if r != 0.0 and abs(r) <= rel_tol and r * rn > 0:
                roots.append(a)
    return roots


def _merge(roots: list[float], F: _Residual) -> tuple[float, ...]:
    """Ascending, with roots closer than 2 X_TOL merged (the one with the smaller |F| kept)."""
    out: list[float] = []
    for a in sorted(roots):
        if out and a - out[-1] < 2 * X_TOL:
            if abs(F(a)) < abs(F(out[-1])):
                out[-1] = a
            continue
        out.append(a)
    return tuple(out)


def _bracket_roots(F: _Residual, lo: float, hi: float) -> list[float]:
    """The refined sign changes of F in [lo, hi] that are matches (|F| <= :data:`MATCH_TOL`)."""
    roots = []
    for a, b in F.brackets(lo, hi):
        x = _refine(F, a, b)
        if math.isfinite(x) and abs(F(x)) <= MATCH_TOL:
            roots.append(x)
    return roots


def _find_roots(F: _Residual, grid_pts: tuple[float, ...], rel_tol: float) -> list[float]:
    """Probe the near misses of the scanned grid, then refine every sign change (the module
    docstring, steps 2 and 3)."""
    lo, hi = grid_pts[0], grid_pts[-1]
    roots: list[float] = []
    pts = [(a, F(a)) for a in grid_pts if math.isfinite(F(a))]
    for i in _probe_candidates(pts, PROBE_TOL):
        alpha, r, crossed = _probe(F, pts[i - 1][0], pts[i][0], pts[i + 1][0])
        if not crossed and abs(r) <= rel_tol:
            roots.append(alpha)  # a tangent root: the minimum touches the target
    roots += _end_roots([(a, r) for a, r in F.usable() if lo <= a <= hi], rel_tol)
    return roots + _bracket_roots(F, lo, hi)


def _probe_nearest(F: _Residual, grid_pts: tuple[float, ...]) -> None:
    """For no root: probe the grid point nearest the target when it is an interior minimum of
    |F| (a probe closer than :data:`PROBE_TOL` has been done already)."""
    pts = [(a, F(a)) for a in grid_pts if math.isfinite(F(a))]
    if pts:
        i = min(range(len(pts)), key=lambda k: abs(pts[k][1]))
        if i in _probe_candidates(pts, math.inf):
            _probe(F, pts[i - 1][0], pts[i][0], pts[i + 1][0], MAX_PROBE_NEAREST)


def _nearest(F: _Residual, lo: float, hi: float) -> float:
    """The evaluated alpha of [lo, hi] whose peak is nearest the target (NaN if none usable)."""
    usable = [(a, r) for a, r in F.usable() if lo <= a <= hi]
    return min(usable, key=lambda p: abs(p[1]))[0] if usable else math.nan


def _check_search(target: float, alpha_max: float, rel_tol: float) -> None:
    if not (math.isfinite(target) and target > 0):
        raise ValueError(
            f"target_disp_m: {target!r} m; the detailed model's peak must be a finite number > 0 m"
        )
    if not (math.isfinite(alpha_max) and alpha_max > 0):
        raise ValueError(f"alpha_max: {alpha_max!r}; must be a finite number > 0")
    if not (math.isfinite(rel_tol) and 0 < rel_tol <= MATCH_TOL):
        raise ValueError(f"rel_tol: {rel_tol!r}; must be in (0, {MATCH_TOL}]")


def search(
    peak: PeakFunction, target: float, alpha_max: float = 2.0, rel_tol: float = 1e-3
) -> TrainAction:
    """alpha* for any peak function: the roots of peak(alpha) / target - 1 on [0, alpha_max].

    ``peak(alpha)`` returns a peak displacement (m; NaN or inf for a diverged run), ``target``
    the peak to reproduce (m), ``rel_tol`` the relative tolerance of a root on a grid point or
    at a tangent minimum (a sign change is refined to :data:`X_TOL` in alpha). See the module
    docstring for the method and the choices. :func:`alpha_star` is this search over the
    simplified model.
    """
    target, alpha_max, rel_tol = float(target), float(alpha_max), float(rel_tol)
    _check_search(target, alpha_max, rel_tol)
    F = _Residual(peak, target)
    grid_pts = grid(alpha_max)
    lo, hi = grid_pts[0], grid_pts[-1]
    found = _find_roots(F, grid_pts, rel_tol)
    if not found:
        _probe_nearest(F, grid_pts)
        found = _bracket_roots(F, lo, hi)  # that probe may have found a crossing
    roots = _merge(found, F)
    if roots:
        kept: float | None = roots[0]
        nearest = roots[0]
        status = "one_root" if len(roots) == 1 else "several_roots"
    else:
        kept, status = None, "no_root"
        nearest = _nearest(F, lo, hi)
    residual = F(nearest) if math.isfinite(nearest) else math.nan
    ratios = {a: F(a) + 1.0 for a in (1.0, 0.3, 0.0)}
    return TrainAction(
        alpha_star=kept,
        status=status,
        roots=roots,
        residual=residual,
        nearest_alpha=nearest,
        grid=grid_pts,
        grid_ratio=tuple(F(a) + 1.0 for a in grid_pts),
        ratio_alpha_1=ratios[1.0],
        ratio_alpha_0_3=ratios[0.3],
        ratio_alpha_0=ratios[0.0],
        n_runs=len(F.values),
        diverged=tuple(sorted(a for a, r in F.values.items() if not math.isfinite(r))),
    )


def simplified_peak(structure: Structure, motion: Motion, dt: float | None = None) -> PeakFunction:
    """peak(alpha): the simplified model's peak |structure displacement| (m) with mass
    M_s + alpha M_t, NaN if the run diverged; the same numbers as
    ``run_simplified(structure, motion, dt, train_mass_fraction=alpha).max_disp_m``.

    The motion is resampled once (``dt`` in s, default :func:`solver.simplified.default_dt`)
    and each call runs :func:`solver.simplified.sdof_kernel` on it directly, with the
    structure's hysteresis parameters and dashpot and an empty history buffer.
    """
    dt = sp.default_dt(structure, motion) if dt is None else sp.check_dt(dt)
    ag = motion.resampled(dt)
    params = structure.hysteresis_params()
    c = structure.c
    hist = np.zeros((5, 0))

    def peak(alpha: float) -> float:
        mass = sp.participating_mass(structure, sp.check_train_mass_fraction(alpha))
        out = sp.sdof_kernel(ag, dt, mass, c, params, sp.TOL, sp.MAX_ITER, False, hist)
        return out[2] if out[0] == sp.OK else math.nan

    return peak


def alpha_star(
    structure: Structure,
    motion: Motion,
    target_disp_m: float,
    alpha_max: float = 2.0,
    dt: float | None = None,
    rel_tol: float = 1e-3,
) -> TrainAction:
    """The participating train-mass fraction alpha* of ``structure`` under ``motion``.

    The smallest alpha in [0, ``alpha_max``] (dimensionless) for which the simplified model
    with mass M_s + alpha M_t (skeleton and dashpot as defined from T_eq with 100 % train)
    reaches the peak structure displacement ``target_disp_m`` (m; the detailed model's), with
    every root found, the residual, the status and the simplified/detailed ratios at alpha =
    1, 0.3 and 0. ``dt`` (s) is the simplified model's step (default
    :func:`solver.simplified.default_dt`); ``rel_tol`` as in :func:`search`. Returns a
    :class:`TrainAction`; the method and its choices are in the module docstring.
    """
    return search(simplified_peak(structure, motion, dt), target_disp_m, alpha_max, rel_tol)
