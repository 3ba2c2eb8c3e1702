"""Hysteretic restoring-force rules of the structure SDOF, as numba kernels over flat arrays.

Three rules share one interface (a parameter array ``P`` from :func:`make_params`, a committed
state ``S`` and a trial state ``T`` of length :data:`NSTATE`):

``linear``
    f = K1 d.

``bilinear`` (kinematic hardening; identical to OpenSees ``Steel01`` with b = K2/K1 and no
isotropic hardening)
    Elastic with K1 between the two bounding lines f = K2 d +/- P_y (1 - K2/K1); on a bounding
    line the tangent is K2. There is no cap: the post-yield branch never ends.

``standard`` (peak-oriented degrading tri-linear, Clough/Takeda family; docs/architecture.md §4.1)
    1. Skeleton, symmetric: K1 up to the yield point (d_y, P_y), K2 = K1/10 up to the maximum
       point (d_m, P_m), K3 = K1 * 1e-3 beyond. The response follows the skeleton whenever the
       displacement exceeds the peak reached so far on that side.
    2. Unloading (moving towards zero force): stiffness K_u = K1 (d_max/d_y)^(-0.4), where
       d_max is the largest displacement reached on the side being unloaded from (K_u = K1
       before that side has yielded).
    3. Reloading (after the force has crossed zero): a straight line aimed at the peak point
       reached on the side the motion heads to, or at its yield point if that side has not
       yielded yet.
    4. Inner loops, with memory: each reversal while the force is still on the side being
       left (and not at that side's peak) records an *unloading point* of that side on a
       stack of up to :data:`NMEM` points per side (the newest on top). A later move towards
       that side aims at the newest recorded point ahead of it; when the path reaches that
       point the point is forgotten and the move continues on the line it was on before the
       inner loop (aimed at the next older point, then at the peak, rule 3, then along the
       skeleton, rule 1). An inner loop therefore closes where it started and the outer
       branch carries on as if it had not happened (Masing-type memory), so a closed loop
       dissipates. Reaching the skeleton
       forgets all the points of that side. If a side's stack is full, a new point drops its
       oldest point (only loops nested more than NMEM deep lose memory). A reloading line is
       never flatter than K3: aimed at a point of almost the same force it runs at K3, and a
       point that is no longer ahead of the path or not above its force when it comes to the
       top of the stack is forgotten as well.

Displacements are in m, forces in N, stiffnesses in N/m. ``trial`` evaluates the force at a
new displacement reached monotonically from the committed state (the path may cross several
branches inside one step); ``commit`` accepts it. ``T`` is a *trial* state: its header (the
first :data:`NHEAD` entries) is complete, but of the memory area it holds only what the trial
changed (``T[S_WSLOT:S_WSLOT + T[S_WLEN]]``); ``commit(S, T)`` copies exactly that, so a
trial and a commit cost O(1) whatever the depth of the memory. Use ``T`` only as the
argument of ``commit`` after a ``trial`` from the same ``S``. Nothing is allocated.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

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

#: numba's typed ``njit`` overloads do not list the internal ``_nrt`` option, so the options
#: dictionary is passed through this untyped alias
_njit: Callable[..., Any] = njit
_F = TypeVar("_F", bound=Callable[..., Any])


def _kernel(fn: _F) -> _F:
    """``njit(**_KERNEL)``, typed as the identity so that callers keep ``fn``'s signature."""
    return cast(_F, _njit(**_KERNEL)(fn))


def _inline_kernel(fn: _F) -> _F:
    """``njit(inline="always", **_KERNEL)``: compiled into its caller; typed as :func:`_kernel`."""
    return cast(_F, _njit(inline="always", **_KERNEL)(fn))


LINEAR, BILINEAR, STANDARD = 0, 1, 2
CODES = {"linear": LINEAR, "bilinear": BILINEAR, "standard": STANDARD}

# parameter layout
P_CODE, P_K1, P_K2, P_K3, P_DY, P_FY, P_DM, P_FM, P_ALPHA = range(9)
NPARAM = 9
# state layout (header): displacement, force, +peak (d, f), -peak (d, f),
# newest unloading point + side (d, f), - side (d, f), last direction, current tangent,
# number of unloading points remembered on the + and - sides (the newest included),
# first index and length of the memory entries written by the last trial
S_D, S_F, S_DP, S_FP, S_DN, S_FN, S_DUP, S_FUP, S_DUN, S_FUN, S_DIR, S_K = range(12)
S_NUP, S_NUN, S_WSLOT, S_WLEN = range(12, 16)
NHEAD = 16
#: unloading points remembered per side (the newest in S_DUP/S_FUP or S_DUN/S_FUN, the older
#: ones, oldest first, as (d, f) pairs from S_MEMP (+ side) and S_MEMN (- side))
NMEM = 16
S_MEMP = NHEAD
S_MEMN = NHEAD + 2 * (NMEM - 1)
NSTATE = NHEAD + 4 * (NMEM - 1)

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


@_kernel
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


@_kernel
def _skeleton(
    K1: float, K2: float, K3: float, dy: float, fy: float, dm: float, fm: float, x: float
) -> tuple[float, float]:
    """Skeleton force and tangent at x >= 0 from scalar parameters (no array argument)."""
    if x <= dy:
        return K1 * x, K1
    if x <= dm:
        return fy + K2 * (x - dy), K2
    return fm + K3 * (x - dm), K3


@_kernel
def skeleton(P: np.ndarray, x: float) -> tuple[float, float]:
    """Skeleton force (N) and tangent (N/m) at displacement magnitude x >= 0 (m)."""
    return _skeleton(P[P_K1], P[P_K2], P[P_K3], P[P_DY], P[P_FY], P[P_DM], P[P_FM], x)


@_kernel
def _push(
    S: np.ndarray, T: np.ndarray, i_n: int, i_ud: int, i_mem: int, d: float, f: float
) -> None:
    """Record (d, f) as the newest unloading point of the side whose count is T[i_n], newest
    point T[i_ud], T[i_ud + 1] and older points from T[i_mem]; note what was written in
    T[S_WSLOT], T[S_WLEN]. The older points are read from S (T holds only the header)."""
    n = int(T[i_n])
    if n > 0:
        if n > NMEM - 1:  # full: drop the oldest point
            for j in range(2 * (NMEM - 2)):
                T[i_mem + j] = S[i_mem + j + 2]
            n = NMEM - 1
            T[S_WSLOT] = i_mem
            T[S_WLEN] = 2 * (NMEM - 1)
        else:
            T[S_WSLOT] = i_mem + 2 * (n - 1)
            T[S_WLEN] = 2
        T[i_mem + 2 * (n - 1)] = T[i_ud]
        T[i_mem + 2 * (n - 1) + 1] = T[i_ud + 1]
    T[i_ud] = d
    T[i_ud + 1] = f
    T[i_n] = n + 1


@_inline_kernel
def _trial_standard(  # noqa: C901  (numba, inlined into every solver step; see the docstring)
    P: np.ndarray, S: np.ndarray, T: np.ndarray, d_new: float
) -> tuple[float, float]:
    """The standard rule's part of :func:`trial` (T's header already copied from S).

    One function on purpose: it is inlined into the Newton loop of both models, and rules 2, 4,
    3 and 1 hand the path (x, y, the tangent, the memory count) on from one to the next.
    """
    K1 = P[P_K1]
    k = K1
    d = S[S_D]
    f = S[S_F]
    delta = d_new - d
    if delta == 0.0:
        T[S_D] = d_new
        return f, S[S_K]
    K2 = P[P_K2]
    K3 = P[P_K3]
    dy = P[P_DY]
    # the side ahead (a) and the side behind (b) of the move; canonical frame: x = s d
    if delta > 0.0:
        s = 1.0
        a_p, a_u, a_n, a_mem = S_DP, S_DUP, S_NUP, S_MEMP
        b_u, b_n, b_mem = S_DUN, S_NUN, S_MEMN
        d_other = -S[S_DN]
    else:
        s = -1.0
        a_p, a_u, a_n, a_mem = S_DN, S_DUN, S_NUN, S_MEMN
        b_u, b_n, b_mem = S_DUP, S_NUP, S_MEMP
        d_other = S[S_DP]
    # rule 4: a reversal with the force still on the side left records an unloading point
    # (not at that side's peak, which is remembered anyway)
    if S[S_DIR] == -s and s * f < 0.0 and -s * d < d_other - _EPS * max(dy, d_other):
        _push(S, T, b_n, b_u, b_mem, d, f)
    x = s * d
    y = s * f
    x_new = s * d_new
    done = False
    y_new = 0.0
    # rule 2: unloading from the side behind
    if y < 0.0:
        ku = K1 * max(d_other / dy, 1.0) ** (-P[P_ALPHA])
        x_zero = x - y / ku
        if x_new <= x_zero:
            y_new = y + ku * (x_new - x)
            k = ku
            done = True
        else:
            x = x_zero
            y = 0.0
    if not done:
        # rules 4 and 3: towards the newest unloading point ahead, the older ones, the peak
        xp = s * S[a_p]
        yp = s * S[a_p + 1]
        n = int(S[a_n])
        scale = _EPS * max(dy, abs(x))
        xt = xp
        yt = yp
        for _ in range(2 * NMEM + 2):  # each point: aim, then forget; then the peak
            if n > 0:
                xt = s * T[a_u]
                yt = s * T[a_u + 1]
                if not (xt > x + scale and xt < xp - scale and yt > y):
                    # passed (or not ahead): forget it, look at the next older point
                    n -= 1
                    if n > 0:
                        T[a_u] = S[a_mem + 2 * (n - 1)]
                        T[a_u + 1] = S[a_mem + 2 * (n - 1) + 1]
                    continue
            elif xp > x + scale:
                xt = xp
                yt = yp
            else:
                break
            kr = (yt - y) / (xt - x)
            if kr < K3:
                kr = K3
            if x_new <= xt:
                y_new = y + kr * (x_new - x)
                k = kr
                done = True
                break
            y = y + kr * (xt - x)
            x = xt
            if n == 0:
                break  # at the peak: on to the skeleton
        if done:
            T[a_n] = n
            if n == 0:
                T[a_u] = S[a_p]
                T[a_u + 1] = S[a_p + 1]
    if not done:
        # rule 1: on the skeleton beyond the peak; the side's memory is cleared
        ys, k = _skeleton(K1, K2, K3, dy, P[P_FY], P[P_DM], P[P_FM], x_new)
        if ys < y:  # never drop below the branch we arrive on (continuity guard)
            ys = y + K3 * (x_new - x)
            k = K3
        y_new = ys
        T[a_p] = d_new
        T[a_p + 1] = s * ys
        T[a_u] = d_new
        T[a_u + 1] = s * ys
        T[a_n] = 0.0
    f_new = s * y_new
    T[S_DIR] = s
    T[S_D] = d_new
    T[S_F] = f_new
    T[S_K] = k
    return f_new, k


@_kernel
def trial(P: np.ndarray, S: np.ndarray, T: np.ndarray, d_new: float) -> tuple[float, float]:
    """Force (N) and tangent (N/m) at displacement d_new (m) from committed state S.

    Writes the corresponding trial state into T (S is not modified; see the module
    docstring for what T holds).
    """
    for i in range(NHEAD):
        T[i] = S[i]
    T[S_WLEN] = 0.0
    code = int(P[P_CODE])
    K1 = P[P_K1]
    if code == BILINEAR:
        K2 = P[P_K2]
        shift = P[P_FY] * (1.0 - K2 / K1)
        f_new = S[S_F] + K1 * (d_new - S[S_D])
        k = K1
        upper = K2 * d_new + shift
        lower = K2 * d_new - shift
        if f_new > upper:
            f_new = upper
            k = K2
        elif f_new < lower:
            f_new = lower
            k = K2
    elif code == LINEAR:
        f_new = K1 * d_new
        k = K1
    else:
        return _trial_standard(P, S, T, d_new)
    T[S_D] = d_new
    T[S_F] = f_new
    T[S_K] = k
    return f_new, k


@_kernel
def commit(S: np.ndarray, T: np.ndarray) -> None:
    """Accept the trial state written by ``trial(P, S, T, d)``: S <- T (the header and the
    memory entries the trial changed)."""
    for i in range(NHEAD):
        S[i] = T[i]
    w = int(T[S_WSLOT])
    for i in range(w, w + int(T[S_WLEN])):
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
