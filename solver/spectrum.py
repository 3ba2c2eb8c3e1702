"""Response spectra: elastic (exact piecewise-linear, Nigam-Jennings) and constant-ductility.

The ground acceleration is taken as linear between samples; for each period the SDOF
x'' + 2 zeta omega x' + omega^2 x = -ag(t) is advanced exactly from sample to sample
(:func:`elastic`: Sd, Sv, Sa and the pseudo values; :func:`sa_only`: the vectorised Sa-only
fast path used by spectral matching). :func:`constant_ductility` gives the required yield
seismic coefficient of the structure SDOF (standard, bilinear or linear rules) for a target
ductility, by bisection on the yield strength.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from solver.arrays import FloatArray
from solver.units import G


@dataclass(frozen=True)
class Spectrum:
    """Elastic spectrum over ``periods`` (s) at damping ratio ``damping``.

    ``sd`` relative displacement (m), ``sv`` relative velocity (m/s), ``sa`` absolute
    acceleration (m/s^2), ``psv`` = omega Sd (m/s) and ``psa`` = omega^2 Sd (m/s^2).
    """

    periods: FloatArray
    damping: float
    sd: FloatArray
    sv: FloatArray
    sa: FloatArray

    @property
    def psv(self) -> FloatArray:
        """Pseudo-velocity omega Sd, m/s."""
        return 2 * np.pi / self.periods * self.sd

    @property
    def psa(self) -> FloatArray:
        """Pseudo-acceleration omega^2 Sd, m/s^2."""
        return (2 * np.pi / self.periods) ** 2 * self.sd

    @property
    def sa_gal(self) -> FloatArray:
        """Absolute acceleration, gal."""
        return self.sa * 100.0


@njit(cache=True)
def _nigam_jennings(
    ag: np.ndarray,
    dt: float,
    periods: np.ndarray,
    zeta: float,
    sd: np.ndarray,
    sv: np.ndarray,
    sa: np.ndarray,
) -> None:
    """Peaks |x|, |v|, |acc| of each period's SDOF into ``sd``, ``sv``, ``sa`` (exact steps)."""
    n = ag.size
    for j in range(periods.size):
        w = 2.0 * math.pi / periods[j]
        sq = math.sqrt(1.0 - zeta * zeta)
        wd = w * sq
        e = math.exp(-zeta * w * dt)
        s = math.sin(wd * dt)
        c = math.cos(wd * dt)
        a11 = e * (zeta / sq * s + c)
        a12 = e * s / wd
        a21 = -w / sq * e * s
        a22 = e * (c - zeta / sq * s)
        t1 = (2 * zeta * zeta - 1) / (w * w * dt)
        t2 = 2 * zeta / (w**3 * dt)
        b11 = e * ((t1 + zeta / w) * s / wd + (t2 + 1 / (w * w)) * c) - t2
        b12 = -e * (t1 * s / wd + t2 * c) - 1 / (w * w) + t2
        b21 = e * (
            (t1 + zeta / w) * (c - zeta / sq * s) - (t2 + 1 / (w * w)) * (wd * s + zeta * w * c)
        ) + 1 / (w * w * dt)
        b22 = -e * (t1 * (c - zeta / sq * s) - t2 * (wd * s + zeta * w * c)) - 1 / (w * w * dt)
        x = 0.0
        v = 0.0
        xm = 0.0
        vm = 0.0
        am = abs(ag[0])
        for i in range(n - 1):
            xn = a11 * x + a12 * v + b11 * ag[i] + b12 * ag[i + 1]
            vn = a21 * x + a22 * v + b21 * ag[i] + b22 * ag[i + 1]
            x = xn
            v = vn
            acc = -(2 * zeta * w * v + w * w * x)
            if abs(x) > xm:
                xm = abs(x)
            if abs(v) > vm:
                vm = abs(v)
            if abs(acc) > am:
                am = abs(acc)
        sd[j] = xm
        sv[j] = vm
        sa[j] = am


def elastic(acc_m_s2: Any, dt: float, periods: Any, damping: float = 0.05) -> Spectrum:
    """Elastic response spectrum of a ground acceleration (m/s^2, sampled every dt s).

    ``periods`` (s, > 0) is a scalar or a vector; ``damping`` the critical ratio in [0, 1).
    Exact for piecewise-linear excitation (Nigam & Jennings 1969). Returns a :class:`Spectrum`.
    """
    ag = np.ascontiguousarray(acc_m_s2, dtype=np.float64).ravel()
    ps = np.atleast_1d(np.asarray(periods, dtype=np.float64))
    if ag.size < 2:
        raise ValueError("acc_m_s2: at least 2 samples are required")
    if not np.all(np.isfinite(ag)):
        raise ValueError("acc_m_s2: samples must be finite numbers")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: {dt!r} s; must be a finite number > 0 s")
    if ps.size == 0 or not np.all(np.isfinite(ps)) or np.any(ps <= 0):
        raise ValueError("periods: need at least one finite period > 0 s")
    if not (0 <= damping < 1):
        raise ValueError(f"damping: {damping!r}; must be in [0, 1)")
    sd = np.empty(ps.size)
    sv = np.empty(ps.size)
    sa = np.empty(ps.size)
    _nigam_jennings(ag, float(dt), ps, float(damping), sd, sv, sa)
    return Spectrum(ps, float(damping), sd, sv, sa)


def of_motion(motion: Any, periods: Any, damping: float = 0.05) -> Spectrum:
    """Elastic spectrum of a :class:`~solver.motion.Motion` (periods in s); see :func:`elastic`."""
    return elastic(motion.acc, motion.dt, periods, damping)


# ---------------------------------------------------------------------------- inelastic
@dataclass(frozen=True)
class InelasticSpectrum:
    """Constant-ductility spectrum of a hysteretic SDOF over ``periods`` (s).

    ``k_hy`` is the required yield seismic coefficient P_y / (M g) (dimensionless) for the
    target ``ductility`` mu = max|u| / d_y; ``disp_m`` the peak displacement (m) at that
    strength; ``achieved`` the ductility actually reached (within the bisection tolerance);
    ``k_elastic`` = omega^2 max|u_elastic| / g, the strength that keeps the SDOF elastic.
    """

    periods: FloatArray
    ductility: float
    damping: float
    hysteresis: str
    k_hy: FloatArray
    disp_m: FloatArray
    achieved: FloatArray
    k_elastic: FloatArray

    @property
    def yield_acc_gal(self) -> FloatArray:
        """Required yield acceleration k_hy g, gal."""
        return self.k_hy * G * 100.0


def _peak_disp(
    ag: FloatArray,
    dt: float,
    omega: float,
    zeta: float,
    k: float,
    kind: str,
    k_hmax_ratio: float,
) -> float:
    """Peak |u| (m) of a unit-mass SDOF with yield coefficient k under ag (m/s^2)."""
    from solver import hysteresis as hy
    from solver.simplified import MAX_ITER, TOL, sdof_kernel

    K1 = omega * omega
    P = hy.make_params(kind, K1, k * G, k_hmax_ratio * k * G, k2_ratio=0.1, k3_ratio=1e-3)
    out = sdof_kernel(ag, dt, 1.0, 2.0 * zeta * omega, P, TOL, MAX_ITER, False, np.zeros((5, 0)))
    if out[0] != 0:
        raise RuntimeError(f"SDOF did not converge (T = {2 * math.pi / omega:.3g} s, k = {k:.3g})")
    return out[2]


def _check_inelastic_args(
    ag0: FloatArray,
    dt: float,
    ps: FloatArray,
    ductility: float,
    damping: float,
    hysteresis: str,
    k_hmax_ratio: float,
    rtol: float,
) -> float:
    """Validate the arguments of :func:`constant_ductility`; returns the ductility mu."""
    if ps.size == 0 or not np.all(np.isfinite(ps)) or np.any(ps <= 0):
        raise ValueError("periods: need at least one finite period > 0 s")
    elastic(ag0, dt, ps[:1], damping)  # validates acc, dt and damping
    mu = float(ductility)
    if not (math.isfinite(mu) and mu >= 1.0):
        raise ValueError(f"ductility: {ductility!r}; must be a finite number >= 1")
    if hysteresis not in ("standard", "bilinear", "linear"):
        raise ValueError(
            f"hysteresis: unknown type {hysteresis!r}; allowed: standard, bilinear, linear"
        )
    if not (math.isfinite(k_hmax_ratio) and k_hmax_ratio >= 1.0):
        raise ValueError(f"k_hmax_ratio: {k_hmax_ratio!r}; must be >= 1 (maximum >= yield)")
    if not (0 < rtol < 0.5):
        raise ValueError(f"rtol: {rtol!r}; must be in (0, 0.5)")
    return mu


def _largest_strength(
    mu_of: Callable[[float], float], ke: float, mu: float, rtol: float, T: float
) -> tuple[float, float]:
    """The largest yield coefficient k whose ductility ``mu_of(k)`` reaches ``mu``, and that
    ductility: scanned down from the elastic strength ``ke`` by factors 0.85, then bisected
    (geometrically) to relative width ``rtol``."""
    hi, lo = ke, ke * 0.85
    m_lo = mu_of(lo)
    while m_lo < mu:
        hi, lo = lo, lo * 0.85
        if lo < ke * 1e-4:
            raise RuntimeError(f"T = {T:g} s: ductility {mu} not reached above k = {lo:g}")
        m_lo = mu_of(lo)
    while hi / lo - 1.0 > rtol:
        mid = math.sqrt(hi * lo)
        m_mid = mu_of(mid)
        if m_mid >= mu:
            lo, m_lo = mid, m_mid
        else:
            hi = mid
    return lo, m_lo


def constant_ductility(
    acc_m_s2: Any,
    dt: float,
    periods: Any,
    ductility: float,
    damping: float = 0.05,
    hysteresis: str = "standard",
    k_hmax_ratio: float = 1.2,
    solver_dt: float | None = None,
    rtol: float = 1e-3,
) -> InelasticSpectrum:
    """Required yield seismic coefficient for a target ductility (constant-ductility spectrum).

    The SDOF is the structure model of :mod:`solver.structure` per unit mass: initial period T
    (s), K2 = K1/10 after yield, maximum force ``k_hmax_ratio`` x yield (railquake's default
    0.6/0.5), K3 = K1/1000 beyond, ``hysteresis`` "standard", "bilinear" or "linear", viscous
    damping ``damping`` on K1, integrated by :func:`solver.simplified.sdof_kernel` (Newmark,
    Newton) at ``solver_dt`` (default min(dt, T/100, 0.005 s)). ``ductility`` mu >= 1.

    For each period the strength is scanned downwards from the elastic strength and the largest
    k_hy whose ductility reaches mu is bracketed, then bisected to relative width ``rtol``
    (the usual convention when several strengths give the same ductility).
    """
    ag0 = np.ascontiguousarray(acc_m_s2, dtype=np.float64).ravel()
    ps = np.atleast_1d(np.asarray(periods, dtype=np.float64))
    mu = _check_inelastic_args(ag0, dt, ps, ductility, damping, hysteresis, k_hmax_ratio, rtol)
    t_in = np.arange(ag0.size) * dt
    k_out, d_out, a_out, ke_out = (np.empty(ps.size) for _ in range(4))
    for j, T in enumerate(ps):
        h = min(dt, T / 100.0, 0.005) if solver_dt is None else float(solver_dt)
        n = int(math.floor(t_in[-1] / h + 1e-9)) + 1
        ag = ag0 if h == dt else np.interp(np.arange(n) * h, t_in, ag0)
        w = 2.0 * math.pi / T
        u_el = _peak_disp(ag, h, w, damping, 1.0, "linear", 1.0)
        ke = w * w * u_el / G
        ke_out[j] = ke

        def mu_of(k: float, ag: FloatArray = ag, h: float = h, w: float = w) -> float:
            return _peak_disp(ag, h, w, damping, k, hysteresis, k_hmax_ratio) * w * w / (k * G)

        if hysteresis == "linear" or mu <= 1.0:
            k, m_k = ke / mu, mu
        else:
            k, m_k = _largest_strength(mu_of, ke, mu, rtol, float(T))
        k_out[j] = k
        a_out[j] = m_k
        d_out[j] = m_k * k * G / (w * w)
    return InelasticSpectrum(ps, mu, float(damping), hysteresis, k_out, d_out, a_out, ke_out)


# ---------------------------------------------------------------------------- Sa only
@njit(cache=True)
def _sa_kernel(
    ag: np.ndarray,
    dt: float,
    periods: np.ndarray,
    zeta: float,
    coef: np.ndarray,
    state: np.ndarray,
    sa: np.ndarray,
) -> None:
    """Sa over all periods at once: time outer, periods inner (independent, SIMD-friendly).

    ``coef`` (10, np) and ``state`` (4, np) are work arrays supplied by the caller.
    """
    m = periods.size
    for j in range(m):
        w = 2.0 * math.pi / periods[j]
        sq = math.sqrt(1.0 - zeta * zeta)
        wd = w * sq
        e = math.exp(-zeta * w * dt)
        s = math.sin(wd * dt)
        c = math.cos(wd * dt)
        t1 = (2 * zeta * zeta - 1) / (w * w * dt)
        t2 = 2 * zeta / (w**3 * dt)
        coef[0, j] = e * (zeta / sq * s + c)
        coef[1, j] = e * s / wd
        coef[2, j] = -w / sq * e * s
        coef[3, j] = e * (c - zeta / sq * s)
        coef[4, j] = e * ((t1 + zeta / w) * s / wd + (t2 + 1 / (w * w)) * c) - t2
        coef[5, j] = -e * (t1 * s / wd + t2 * c) - 1 / (w * w) + t2
        coef[6, j] = e * (
            (t1 + zeta / w) * (c - zeta / sq * s) - (t2 + 1 / (w * w)) * (wd * s + zeta * w * c)
        ) + 1 / (w * w * dt)
        coef[7, j] = -e * (t1 * (c - zeta / sq * s) - t2 * (wd * s + zeta * w * c)) - 1 / (
            w * w * dt
        )
        coef[8, j] = 2 * zeta * w
        coef[9, j] = w * w
        state[0, j] = 0.0
        state[1, j] = 0.0
        state[2, j] = 0.0
        state[3, j] = 0.0
    a11 = coef[0]
    a12 = coef[1]
    a21 = coef[2]
    a22 = coef[3]
    b11 = coef[4]
    b12 = coef[5]
    b21 = coef[6]
    b22 = coef[7]
    k1 = coef[8]
    k2 = coef[9]
    x = state[0]
    v = state[1]
    hi = state[2]
    lo = state[3]
    for i in range(ag.size - 1):
        g0 = ag[i]
        g1 = ag[i + 1]
        for j in range(m):
            xn = a11[j] * x[j] + a12[j] * v[j] + b11[j] * g0 + b12[j] * g1
            vn = a21[j] * x[j] + a22[j] * v[j] + b21[j] * g0 + b22[j] * g1
            x[j] = xn
            v[j] = vn
            acc = k1[j] * vn + k2[j] * xn
            hi[j] = max(hi[j], acc)
            lo[j] = min(lo[j], acc)
    for j in range(m):
        sa[j] = max(hi[j], -lo[j])


def sa_only(
    acc_m_s2: np.ndarray, dt: float, periods: np.ndarray, damping: float = 0.05
) -> np.ndarray:
    """Absolute-acceleration spectrum Sa (m/s^2) only: the fast path of :func:`elastic`.

    No input checks beyond what numpy does (for inner loops such as spectral matching);
    ``acc_m_s2`` samples every ``dt`` s, ``periods`` (s) a vector. Equals ``elastic(...).sa``
    except that the t = 0 sample is not counted.
    """
    ps = np.ascontiguousarray(periods, dtype=np.float64)
    out = np.empty(ps.size)
    _sa_kernel(
        np.ascontiguousarray(acc_m_s2, dtype=np.float64),
        float(dt),
        ps,
        float(damping),
        np.empty((10, ps.size)),
        np.empty((4, ps.size)),
        out,
    )
    return out
