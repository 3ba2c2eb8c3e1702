"""Hysteretic restoring-force rules of the structure SDOF, as numba kernels over flat arrays.

Three rules share one interface (a parameter array ``P`` from :func:`make_params`, a committed
state ``S`` and a trial state ``T`` of length :data:`NSTATE`):

``linear``
    f = K1 d.

``bilinear`` (kinematic hardening; identical to OpenSees ``Steel01`` with b = K2/K1 and no
isotropic hardening)
    Elastic with K1 between the two bounding lines f = K2 d +/- P_y (1 - K2/K1); on a bounding
    line the tangent is K2. There is no cap: the post-yield branch never ends.

``standard`` (peak-oriented degrading tri-linear, Clough/Takeda family; DESIGN.md §4.1)
    1. Skeleton, symmetric: K1 up to the yield point (d_y, P_y), K2 = K1/10 up to the maximum
       point (d_m, P_m), K3 = K1 * 1e-3 beyond. The response follows the skeleton whenever the
       displacement exceeds the peak reached so far on that side.
    2. Unloading (moving towards zero force): stiffness K_u = K1 (d_max/d_y)^(-0.4), where
       d_max is the largest displacement reached on the side being unloaded from (K_u = K1
       before that side has yielded).
    3. Reloading (after the force has crossed zero): a straight line aimed at the peak point
       reached on the side the motion heads to, or at its yield point if that side has not
       yielded yet.
    4. Inner loops: each reversal while the force is still on the side being left records the
       *last unloading point*; a later reloading towards that side aims first at that point
       and, once it is passed, continues to the peak (rule 3) and then the skeleton (rule 1).

Displacements are in m, forces in N, stiffnesses in N/m. ``trial`` evaluates the force at a
new displacement reached monotonically from the committed state (the path may cross several
branches inside one step); ``commit`` (a copy T -> S) accepts it. Nothing is allocated.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: numba options of the state kernels: cached, and compiled without reference counting where
#: numba offers it (they never allocate; the atomic refcount updates numba otherwise emits
#: around their array arguments cost ~30 % of a solver step)
_KERNEL: dict[str, bool] = {"cache": True}
try:
    from numba.core.cpu import CPUTargetOptions

    if hasattr(CPUTargetOptions, "_nrt"):
        _KERNEL["_nrt"] = False
except ImportError:  # pragma: no cover - numba internals moved: plain cached njit
    pass

LINEAR, BILINEAR, STANDARD = 0, 1, 2
CODES = {"linear": LINEAR, "bilinear": BILINEAR, "standard": STANDARD}

# parameter layout
P_CODE, P_K1, P_K2, P_K3, P_DY, P_FY, P_DM, P_FM, P_ALPHA = range(9)
NPARAM = 9
# state layout: displacement, force, +peak (d, f), -peak (d, f),
# last unloading point + side (d, f), - side (d, f), last direction, current tangent
S_D, S_F, S_DP, S_FP, S_DN, S_FN, S_DUP, S_FUP, S_DUN, S_FUN, S_DIR, S_K = range(12)
NSTATE = 12

_EPS = 1e-14


def make_params(
    kind: str,
    K1: float,
    P_y: float,
    P_m: float,
    k2_ratio: float = 0.1,
    k3_ratio: float = 1e-3,
    alpha: float = 0.4,
) -> np.ndarray:
    """Flat parameter array for rule ``kind`` (stiffness N/m, forces N, exponent alpha)."""
    if kind not in CODES:
        raise ValueError(f"hysteresis: unknown type {kind!r}; allowed: {', '.join(CODES)}")
    if not (K1 > 0 and P_y > 0 and P_m >= P_y):
        raise ValueError("hysteresis parameters: need K1 > 0 N/m, P_y > 0 N and P_m >= P_y")
    K2 = K1 * k2_ratio
    d_y = P_y / K1
    d_m = d_y + (P_m - P_y) / K2
    P = np.zeros(NPARAM)
    P[:] = (CODES[kind], K1, K2, K1 * k3_ratio, d_y, P_y, d_m, P_m, alpha)
    return P


@njit(**_KERNEL)
def init_state(P: np.ndarray, S: np.ndarray) -> None:
    """Virgin state: at rest, peaks at the yield points, no unloading point."""
    S[:] = 0.0
    S[S_DP] = P[P_DY]
    S[S_FP] = P[P_FY]
    S[S_DN] = -P[P_DY]
    S[S_FN] = -P[P_FY]
    S[S_DUP] = P[P_DY]
    S[S_FUP] = P[P_FY]
    S[S_DUN] = -P[P_DY]
    S[S_FUN] = -P[P_FY]
    S[S_K] = P[P_K1]


@njit(**_KERNEL)
def _skeleton(K1, K2, K3, dy, fy, dm, fm, x):
    """Skeleton force and tangent at x >= 0 from scalar parameters (no array argument)."""
    if x <= dy:
        return K1 * x, K1
    if x <= dm:
        return fy + K2 * (x - dy), K2
    return fm + K3 * (x - dm), K3


@njit(**_KERNEL)
def skeleton(P: np.ndarray, x: float) -> tuple[float, float]:
    """Skeleton force (N) and tangent (N/m) at displacement magnitude x >= 0 (m)."""
    return _skeleton(P[P_K1], P[P_K2], P[P_K3], P[P_DY], P[P_FY], P[P_DM], P[P_FM], x)


@njit(**_KERNEL)
def _walk(K1, K2, K3, dy, fy, dm, fm, alpha, d, f, dP, fP, dU, fU, dO, d_new):
    """Standard rule, canonical frame: move from (d, f) to d_new > d (see module docstring).

    Takes scalars only (no array), so that numba can inline it without reference counting.
    """
    # rule 2: unloading from the opposite (negative-force) side
    if f < 0.0:
        ku = K1 * max(dO / dy, 1.0) ** (-alpha)
        d_zero = d - f / ku
        if d_new <= d_zero:
            return f + ku * (d_new - d), ku, dP, fP, dU, fU
        d = d_zero
        f = 0.0
    # rules 4 and 3: towards the last unloading point, then the peak
    scale = _EPS * max(dy, abs(d))
    for _ in range(3):
        if dU > d + scale and dU < dP - scale and fU > f:
            dT = dU
            fT = fU
            to_unloading_point = True
        elif dP > d + scale:
            dT = dP
            fT = fP
            to_unloading_point = False
        else:
            break
        kr = (fT - f) / (dT - d)
        if kr < K3:
            kr = K3
        if d_new <= dT:
            return f + kr * (d_new - d), kr, dP, fP, dU, fU
        f = f + kr * (dT - d)
        d = dT
        if to_unloading_point:
            dU = dP
            fU = fP
    # rule 1: on the skeleton beyond the peak
    fs, ks = _skeleton(K1, K2, K3, dy, fy, dm, fm, d_new)
    if fs < f:  # never drop below the branch we arrive on (continuity guard)
        fs = f + K3 * (d_new - d)
        ks = K3
    return fs, ks, d_new, fs, d_new, fs


@njit(**_KERNEL)
def trial(P: np.ndarray, S: np.ndarray, T: np.ndarray, d_new: float) -> tuple[float, float]:
    """Force (N) and tangent (N/m) at displacement d_new (m) from committed state S.

    Writes the corresponding trial state into T (S is not modified).
    """
    for i in range(NSTATE):
        T[i] = S[i]
    code = int(P[P_CODE])
    K1 = P[P_K1]
    d = S[S_D]
    f = S[S_F]
    delta = d_new - d
    if code == LINEAR:
        f_new = K1 * d_new
        k = K1
    elif code == BILINEAR:
        K2 = P[P_K2]
        shift = P[P_FY] * (1.0 - K2 / K1)
        f_new = f + K1 * delta
        k = K1
        upper = K2 * d_new + shift
        lower = K2 * d_new - shift
        if f_new > upper:
            f_new = upper
            k = K2
        elif f_new < lower:
            f_new = lower
            k = K2
    else:
        if delta == 0.0:
            T[S_D] = d_new
            return f, S[S_K]
        K2 = P[P_K2]
        K3 = P[P_K3]
        dy = P[P_DY]
        fy = P[P_FY]
        dm = P[P_DM]
        fm = P[P_FM]
        alpha = P[P_ALPHA]
        s = 1.0 if delta > 0.0 else -1.0
        reversing = S[S_DIR] != 0.0 and S[S_DIR] != s
        if s > 0.0:
            if reversing and f < 0.0:
                T[S_DUN] = d
                T[S_FUN] = f
            fw, k, dP, fP, dU, fU = _walk(
                K1,
                K2,
                K3,
                dy,
                fy,
                dm,
                fm,
                alpha,
                d,
                f,
                S[S_DP],
                S[S_FP],
                S[S_DUP],
                S[S_FUP],
                -S[S_DN],
                d_new,
            )
            f_new = fw
            T[S_DP] = dP
            T[S_FP] = fP
            T[S_DUP] = dU
            T[S_FUP] = fU
        else:
            if reversing and f > 0.0:
                T[S_DUP] = d
                T[S_FUP] = f
            fw, k, dP, fP, dU, fU = _walk(
                K1,
                K2,
                K3,
                dy,
                fy,
                dm,
                fm,
                alpha,
                -d,
                -f,
                -S[S_DN],
                -S[S_FN],
                -S[S_DUN],
                -S[S_FUN],
                S[S_DP],
                -d_new,
            )
            f_new = -fw
            T[S_DN] = -dP
            T[S_FN] = -fP
            T[S_DUN] = -dU
            T[S_FUN] = -fU
        T[S_DIR] = s
    T[S_D] = d_new
    T[S_F] = f_new
    T[S_K] = k
    return f_new, k


@njit(**_KERNEL)
def commit(S: np.ndarray, T: np.ndarray) -> None:
    """Accept the trial state: S <- T."""
    for i in range(NSTATE):
        S[i] = T[i]


@njit(cache=True)
def drive(P: np.ndarray, d_path: np.ndarray, f_out: np.ndarray, k_out: np.ndarray) -> None:
    """Quasi-static displacement-controlled test: commit each point of d_path (m).

    Writes the force (N) and tangent (N/m) at each point into f_out and k_out.
    """
    S = np.empty(NSTATE)
    T = np.empty(NSTATE)
    init_state(P, S)
    for i in range(d_path.size):
        f, k = trial(P, S, T, d_path[i])
        commit(S, T)
        f_out[i] = f
        k_out[i] = k
