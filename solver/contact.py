"""Nonlinear element forces of the detailed model: wheel-rail contact, stoppers, structure spring.

The detailed model (:mod:`solver.detailed`) writes every nonlinear force as a function of a
few *element coordinates* ``e = B^T q`` (and their rates ``ed``), each a linear combination of
the 32 DOFs. The element layout (NE = 23) is:

====== ============================================================================
0-7    vertical position of wheel-rail contact i (wheelset i // 2; even i = left, +y side),
       m; the rail top is at 0, compression delta = -e
8-11   lateral position of wheelset k's contact points relative to the rail
       (y_w + r0 phi_w - u_s), m
12-15  yaw angle of wheelset k, rad
16     structure displacement u_s, m
17-18  lateral carbody-truck displacement at the lateral stopper of truck j, m
19-22  vertical carbody-truck displacement at air spring (truck j, side: left, right), m
====== ============================================================================

:func:`element_forces` returns the *internal* element forces ``s`` (the generalised force on
the DOFs is ``B s``; ``s`` resists a positive ``e``), in N (N m for yaw), and fills ``aux``:
per wheel the tread load Q (N), the creep force resultant (N), the lateral creep force (N) and
mu Q (N); per wheelset the signed lateral flange force on the wheelset (N). Models:

* Hertz: Q = (delta/G)^1.5 for delta > 0, else 0 (lift-off). With keep-on-track, below the
  static compression delta0 the spring continues linearly with the static tangent
  1.5 Q0/delta0 (tension allowed, the wheel never leaves the rail).
* Creep (per wheel, side s = +1 left / -1 right): creepages
  xi_x = -s (lambda y / r0 + b0 psi_dot / V), xi_y = y_dot / V - psi; linear Kalker forces
  F = -f (Q/Q0)^(2/3) xi, saturated with Shen-Hedrick-Elkins on the resultant:
  F = mu Q (u - u^2/3 + u^3/27) for u = F_lin/(mu Q) < 3, mu Q beyond. Spin is neglected.
* Flange: beyond the gap, F = k_r (|y| - gap) pushes the wheelset back; the flanging wheel
  (the side the wheelset moved to) gets the vertical component F / tan(angle) upwards.
* Stoppers: bilinear with a gap, zero force inside, k (|e - e0| - gap) beyond.
* Structure: the hysteresis rule of :mod:`solver.hysteresis` (trial state written to T).

A "linear contact" mode (verification only) replaces Hertz by a linear spring (tension
allowed), adds a linear lateral wheel-rail spring, keeps the creep linear (no saturation, no
load scaling) and switches off flange contact and stoppers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from solver import hysteresis as hy

NE = 23
E_VERT, E_LAT, E_YAW, E_STRUCT, E_LSTOP, E_VSTOP = 0, 8, 12, 16, 17, 19

# parameter layout of ``par``
(
    C_Q0,
    C_G,
    C_D0,
    C_KH0,
    C_MU,
    C_F11,
    C_F22,
    C_V,
    C_R0,
    C_B0,
    C_LAMBDA,
    C_GAP,
    C_KR,
    C_TANA,
    C_LS_GAP,
    C_LS_K,
    C_VS_GAP,
    C_VS_K,
    C_KEEP,
    C_LINEAR,
    C_KLAT_LIN,
) = range(21)
NPAR = 21

# aux layout: per wheel i (8): Q, creep resultant, lateral creep, mu Q; per wheelset k: flange
A_Q, A_CREEP, A_CREEP_Y, A_MUQ, A_FLANGE = 0, 8, 16, 24, 32
NAUX = 36


@njit(cache=True, fastmath={"nsz", "arcp", "contract", "reassoc"})
def element_forces(  # noqa: C901  (numba, called in every Newton iteration; see the docstring)
    e: np.ndarray,
    ed: np.ndarray,
    eoff: np.ndarray,
    par: np.ndarray,
    P: np.ndarray,
    S: np.ndarray,
    T: np.ndarray,
    s: np.ndarray,
    aux: np.ndarray,
) -> None:
    """Internal element forces ``s`` (N, N m) at coordinates ``e`` (m, rad) and rates ``ed``.

    ``eoff``: reference (static) values of the stopper coordinates; ``par``: parameters
    (layout ``C_*``); ``P, S, T``: hysteresis parameters, committed and trial states of the
    structure spring. Fills ``aux`` (layout ``A_*``). Allocates nothing. One function on
    purpose: the per-wheel loops share the wheel loads and the parameters read once at the top,
    and it runs inside the detailed kernel's inner loop (~3 times a step).
    """
    Q0 = par[C_Q0]
    G = par[C_G]
    d0 = par[C_D0]
    kh0 = par[C_KH0]
    mu = par[C_MU]
    f11 = par[C_F11]
    f22 = par[C_F22]
    V = par[C_V]
    r0 = par[C_R0]
    b0 = par[C_B0]
    lam = par[C_LAMBDA]
    linear = par[C_LINEAR] != 0.0
    keep = par[C_KEEP] != 0.0
    inv_g = 1.0 / G
    inv_d0 = 1.0 / d0
    inv_v = 1.0 / V
    lam_r0 = lam / r0
    b0_v = b0 * inv_v
    # vertical: tread loads
    for i in range(8):
        d = -e[i]
        if linear:
            q = kh0 * d
        elif d >= d0 or (d > 0.0 and not keep):
            x = d * inv_g
            q = x * math.sqrt(x)
        elif keep:
            q = Q0 + kh0 * (d - d0)
        else:
            q = 0.0
        aux[A_Q + i] = q
        s[i] = -q
    # lateral and yaw: creep and flange, per wheelset
    for k in range(4):
        y = e[E_LAT + k]
        yd = ed[E_LAT + k]
        psi = e[E_YAW + k]
        psid = ed[E_YAW + k]
        fy_sum = 0.0
        mz = 0.0
        for side in range(2):
            i = 2 * k + side
            sg = 1.0 if side == 0 else -1.0
            q = aux[A_Q + i]
            xix = -sg * (lam_r0 * y + b0_v * psid)
            xiy = yd * inv_v - psi
            if linear:
                fx = -f11 * xix
                fy = -f22 * xiy
                aux[A_MUQ + i] = math.inf
            elif q > 0.0:
                if keep and q < Q0:
                    scale = (q / Q0) ** (2.0 / 3.0)
                else:
                    scale = -e[i] * inv_d0
                fx = -f11 * scale * xix
                fy = -f22 * scale * xiy
                flin = math.sqrt(fx * fx + fy * fy)
                muq = mu * q
                u = flin / muq
                if u < 3.0:
                    ratio = 1.0 - u / 3.0 + u * u / 27.0
                else:
                    ratio = 1.0 / u
                fx *= ratio
                fy *= ratio
                aux[A_MUQ + i] = muq
            else:
                fx = 0.0
                fy = 0.0
                aux[A_MUQ + i] = 0.0
            aux[A_CREEP + i] = math.sqrt(fx * fx + fy * fy)
            aux[A_CREEP_Y + i] = fy
            fy_sum += fy
            mz += -sg * b0 * fx
        # flange
        fl = 0.0
        if linear:
            fy_sum += -par[C_KLAT_LIN] * y
        else:
            over = abs(y) - par[C_GAP]
            if over > 0.0:
                f = par[C_KR] * over
                if y > 0.0:
                    fl = -f
                    s[2 * k] -= f / par[C_TANA]
                else:
                    fl = f
                    s[2 * k + 1] -= f / par[C_TANA]
        aux[A_FLANGE + k] = fl
        s[E_LAT + k] = -(fy_sum + fl)
        s[E_YAW + k] = -mz
    # structure spring
    f, _k = hy.trial(P, S, T, e[E_STRUCT])
    s[E_STRUCT] = f
    # stoppers
    for j in range(2):
        s[E_LSTOP + j] = _gap_spring(e[E_LSTOP + j] - eoff[E_LSTOP + j], par[C_LS_GAP], par[C_LS_K])
    for j in range(4):
        s[E_VSTOP + j] = _gap_spring(e[E_VSTOP + j] - eoff[E_VSTOP + j], par[C_VS_GAP], par[C_VS_K])


@njit(cache=True)
def _gap_spring(x: float, gap: float, k: float) -> float:
    """Force of a bilinear gap spring (stiffness ``k`` beyond ``|x| > gap``), signed like x."""
    over = abs(x) - gap
    if over <= 0.0:
        return 0.0
    return k * over if x > 0.0 else -k * over


def empty_aux() -> np.ndarray:
    """A zeroed ``aux`` array."""
    return np.zeros(NAUX)
