"""Elastic response spectra by the exact piecewise-linear (Nigam-Jennings) method.

The ground acceleration is taken as linear between samples; for each period the SDOF
x'' + 2 zeta omega x' + omega^2 x = -ag(t) is advanced exactly from sample to sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Spectrum:
    """Elastic spectrum over ``periods`` (s) at damping ratio ``damping``.

    ``sd`` relative displacement (m), ``sv`` relative velocity (m/s), ``sa`` absolute
    acceleration (m/s^2), ``psv`` = omega Sd (m/s) and ``psa`` = omega^2 Sd (m/s^2).
    """

    periods: np.ndarray
    damping: float
    sd: np.ndarray
    sv: np.ndarray
    sa: np.ndarray

    @property
    def psv(self) -> np.ndarray:
        """Pseudo-velocity omega Sd, m/s."""
        return 2 * np.pi / self.periods * self.sd

    @property
    def psa(self) -> np.ndarray:
        """Pseudo-acceleration omega^2 Sd, m/s^2."""
        return (2 * np.pi / self.periods) ** 2 * self.sd

    @property
    def sa_gal(self) -> np.ndarray:
        """Absolute acceleration, gal."""
        return self.sa * 100.0


@njit(cache=True)
def _nigam_jennings(ag, dt, periods, zeta, sd, sv, sa):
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
