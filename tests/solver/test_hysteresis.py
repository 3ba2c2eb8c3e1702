"""Property tests (hypothesis) of the hysteresis rules and the energy balance of a dynamic run.

Displacement paths are random sequences of turning points (in units of the yield
displacement d_y) driven quasi-statically through :func:`solver.hysteresis.drive`.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from solver import Motion, Structure, run_simplified
from solver import hysteresis as hy

SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
#: sub-step of the refined paths, in units of d_y
H = 0.01

#: turning points in units of d_y: small (around yield) and large (well into K2 and K3)
turning_points = st.lists(
    st.one_of(st.floats(min_value=-1.5, max_value=1.5), st.floats(min_value=-8.0, max_value=8.0)),
    min_size=1,
    max_size=12,
)
params = st.tuples(
    st.floats(min_value=0.1, max_value=1.0),  # k_hy
    st.floats(min_value=1.0, max_value=2.0),  # k_hmax / k_hy
)


def _params(kind: str, k_hy: float, ratio: float) -> np.ndarray:
    return Structure(
        0.8, 150.0, k_hy=k_hy, k_hmax=k_hy * ratio, hysteresis=kind
    ).hysteresis_params()


def _refine(points: list[float], d_y: float, start: float = 0.0) -> np.ndarray:
    """Piecewise-linear path start -> points (units of d_y) with sub-steps <= H d_y, in m."""
    pts = [start] + list(points)
    out = [np.array([start])]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        n = max(1, int(np.ceil(abs(b - a) / H)))
        out.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(out) * d_y


def _drive(P: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = np.empty(d.size)
    k = np.empty(d.size)
    hy.drive(P, np.ascontiguousarray(d), f, k)
    return f, k


def _skeleton(P: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Skeleton force (N), odd in d (m)."""
    return np.array([np.sign(x) * hy.skeleton(P, abs(x))[0] for x in d])


@SETTINGS
@given(points=turning_points, p=params)
def test_standard_force_inside_skeleton_envelope(points, p):
    """The skeleton envelope of the standard rule, precisely.

    Let D+_i = max(d_y, max_{j<i} d_j) and D-_i = max(d_y, max_{j<i} -d_j) be the peak
    displacements reached on each side before point i (a virgin side's "peak" is its yield
    point), and F the skeleton. Then
      (a) beyond the previous peak on a side (d_i > D+_i, or -d_i > D-_i) the force is on the
          skeleton: f_i = F(d_i);
      (b) otherwise the force never exceeds the peak force reached on its side:
          -F(D-_i) <= f_i <= F(D+_i).
    """
    P = _params("standard", *p)
    dy = P[hy.P_DY]
    d = _refine(points, dy)
    f, _ = _drive(P, d)
    fy = P[hy.P_FY]
    tol = 1e-9 * fy
    prev = np.concatenate([[0.0], d[:-1]])
    d_pos = np.maximum(dy, np.maximum.accumulate(prev))
    d_neg = np.maximum(dy, np.maximum.accumulate(-prev))
    skel = _skeleton(P, d)
    beyond = (d > d_pos) | (-d > d_neg)
    np.testing.assert_allclose(f[beyond], skel[beyond], rtol=1e-9, atol=tol)
    inside = ~beyond
    f_pos = _skeleton(P, d_pos)
    f_neg = _skeleton(P, d_neg)
    assert np.all(f[inside] <= f_pos[inside] + tol)
    assert np.all(f[inside] >= -f_neg[inside] - tol)


@SETTINGS
@given(points=turning_points, p=params)
def test_bilinear_and_linear_envelopes(points, p):
    """bilinear: |f - K2 d| <= P_y (1 - K2/K1) (the two bounding lines), slope K1 inside;
    linear: f = K1 d exactly."""
    P = _params("bilinear", *p)
    K1, K2, fy = P[hy.P_K1], P[hy.P_K2], P[hy.P_FY]
    d = _refine(points, P[hy.P_DY])
    f, k = _drive(P, d)
    shift = fy * (1 - K2 / K1)
    assert np.all(np.abs(f - K2 * d) <= shift * (1 + 1e-12))
    on_line = np.abs(np.abs(f - K2 * d) - shift) <= 1e-9 * fy
    assert np.all(k[~on_line] == K1)
    P = _params("linear", *p)
    f, k = _drive(P, d)
    np.testing.assert_allclose(f, K1 * d, rtol=1e-12, atol=1e-12 * fy)
    assert np.all(k == K1)


@SETTINGS
@given(points=turning_points, p=params, frac=st.floats(min_value=0.01, max_value=0.9))
def test_standard_unloading_stiffness(points, p, frac):
    """From any state with force f != 0, a step towards zero force follows
    K_u = K1 (d_max / d_y)^-0.4, d_max the largest displacement reached on the side of f
    (K_u = K1 while that side has not yielded). Checked as secant and tangent."""
    P = _params("standard", *p)
    K1, dy, fy = P[hy.P_K1], P[hy.P_DY], P[hy.P_FY]
    d = _refine(points, dy)
    f, _ = _drive(P, d)
    if abs(f[-1]) < 1e-3 * fy:
        return
    side = np.sign(f[-1])
    d_max = max(dy, float(np.max(side * d)))
    k_u = K1 * (d_max / dy) ** -0.4
    step = frac * abs(f[-1]) / k_u  # stays on the same side of zero force
    d2 = np.append(d, d[-1] - side * step)
    f2, k2 = _drive(P, d2)
    assert (f2[-2] - f2[-1]) / (side * step) == pytest.approx(k_u, rel=1e-7)
    assert k2[-1] == pytest.approx(k_u, rel=1e-12)


@SETTINGS
@given(points=turning_points, p=params)
def test_bilinear_unloading_stiffness_is_K1(points, p):
    P = _params("bilinear", *p)
    d = _refine(points, P[hy.P_DY])
    f, _ = _drive(P, d)
    if abs(f[-1]) < 1e-3 * P[hy.P_FY]:
        return
    side = np.sign(f[-1])
    step = 0.5 * abs(f[-1]) / P[hy.P_K1]
    f2, k2 = _drive(P, np.append(d, d[-1] - side * step))
    assert (f2[-2] - f2[-1]) / (side * step) == pytest.approx(P[hy.P_K1], rel=1e-7)
    assert k2[-1] == P[hy.P_K1]


#: turning points of a closed loop: up to 18 turns, small and large, so that loops nest
loop_points = st.lists(
    st.one_of(st.floats(min_value=-1.5, max_value=1.5), st.floats(min_value=-8.0, max_value=8.0)),
    min_size=1,
    max_size=18,
)


def _closed_work(P: np.ndarray, history: list[float], loop: list[float]) -> tuple[float, float]:
    """Work (J-like units: N m) of the closed path history[-1] -> loop -> history[-1] after
    ``history``, and its quadrature tolerance.

    W is integrated with the trapezoidal rule on sub-steps h = H d_y. The rules are piecewise
    linear in d, so the quadrature is exact except on sub-steps containing a kink, where the
    error is at most K1 h^2 / 8; the tolerance allows 8 kinks per monotonic leg.
    """
    K1, dy = P[hy.P_K1], P[hy.P_DY]
    pre = _refine(history, dy)
    d0 = history[-1]
    ring = _refine(loop + [d0], dy, start=d0)[1:]
    d = np.concatenate([pre, ring])
    f, _ = _drive(P, d)
    n0 = pre.size - 1
    work = float(np.sum(0.5 * (f[n0:-1] + f[n0 + 1 :]) * np.diff(d[n0:])))
    h = H * dy
    tol = 8 * (len(loop) + 1) * K1 * h * h / 8 + 1e-9 * P[hy.P_FY] * dy * (len(loop) + 1)
    return work, tol


@SETTINGS
@example(kind="standard", history=[0.0], loop=[0.5], p=(0.5, 1.2))
@example(kind="standard", history=[4.0, -0.5], loop=[2.0, -3.0, 1.0], p=(0.5, 1.2))
@example(kind="standard", history=[-4.0, 0.6], loop=[0.0, 0.2, -0.3], p=(0.5, 1.2))
@example(kind="bilinear", history=[0.0], loop=[3.0, -3.0], p=(0.5, 1.0))
@given(
    kind=st.sampled_from(["standard", "bilinear", "linear"]),
    history=turning_points,
    loop=loop_points,
    p=params,
)
def test_closed_loop_never_creates_energy(kind, history, loop, p):
    """After any prior history (up to 12 turns) ending at d0, a displacement path leaving d0,
    turning up to 18 times (nested inner loops of any shape) and returning to d0 absorbs
    work: W = closed integral of f dd >= -tol (see _closed_work for the quadrature)."""
    work, tol = _closed_work(_params(kind, *p), history, loop)
    assert work >= -tol, (work, tol)


def _loop_work(kind: str, history: list[float], loop: list[float]) -> float:
    """Work (units of P_y d_y) of the closed path history[-1] -> loop -> history[-1]."""
    P = _params(kind, 0.5, 1.2)
    work, _ = _closed_work(P, history, loop)
    return work / (P[hy.P_FY] * P[hy.P_DY])


def test_standard_nested_loop_dissipates():
    """The nested loop that created energy when rule 4 remembered one unloading point per side
    (about -0.022 P_y d_y): yield to -4 d_y, reload to U = +0.6 d_y, then 0 -> 0.2 -> -0.3 ->
    0.6 d_y. With the memory it dissipates, and it dissipates the same as its two loops taken
    apart (0.6 -> 0 -> 0.2 -> 0.6 plus 0.2 -> -0.3 -> 0.2: the inner loop closes at 0.2 and
    the outer branch continues unchanged; here the outer loop is elastic, work 0)."""
    nested = _loop_work("standard", [-4.0, 0.6], [0.0, 0.2, -0.3])
    assert nested > 1e-3
    outer = _loop_work("standard", [-4.0, 0.6], [0.0, 0.2])
    inner = _loop_work("standard", [-4.0, 0.6, 0.0, 0.2], [-0.3])
    assert nested == pytest.approx(outer + inner, abs=1e-9)
    assert _loop_work("standard", [-4.0, 0.6], [0.0, -0.3]) > 0.0
    # the same decomposition with a yielding outer loop: 1.5 -> -2 -> 0.5 (-> -1 -> 0.5) -> 1.5
    nested = _loop_work("standard", [-4.0, 1.5], [-2.0, 0.5, -1.0])
    outer = _loop_work("standard", [-4.0, 1.5], [-2.0, 0.5])
    inner = _loop_work("standard", [-4.0, 1.5, -2.0, 0.5], [-1.0])
    assert outer > 0.5 and inner > 0.05
    assert nested == pytest.approx(outer + inner, abs=1e-9)


def _force_at(P: np.ndarray, turns: list[float], value: float, leg: int) -> float:
    """Force (units of P_y) at displacement ``value`` (units d_y) on leg ``leg`` (0-based)."""
    dy, fy = P[hy.P_DY], P[hy.P_FY]
    d = _refine(turns, dy)
    f, _ = _drive(P, d)
    pts = [0.0, *turns]
    ends = np.cumsum([int(np.ceil(abs(b - a) / H)) for a, b in zip(pts[:-1], pts[1:], strict=True)])
    lo = 0 if leg == 0 else ends[leg - 1]
    x = d[lo : ends[leg] + 1] / dy
    i = int(np.argmin(np.abs(x - value)))
    assert abs(x[i] - value) < 1e-9
    return float(f[lo + i] / fy)


@SETTINGS
@given(
    history=turning_points,
    back=st.floats(min_value=0.02, max_value=10.0),
    ahead=st.floats(min_value=0.02, max_value=3.0),
    p=params,
)
def test_standard_inner_loop_closes_where_it_started(history, back, ahead, p):
    """Memory (rule 4): after any history ending at R, reached moving in direction s with the
    force on that side (s f(R) >= 0.05 P_y, see below), an excursion back by ``back`` d_y and
    a return to R land on f(R) again, and the path onwards (``ahead`` d_y beyond R) is the one
    without the excursion (the same displacement samples, compared one by one)."""
    P = _params("standard", *p)
    dy = P[hy.P_DY]
    pts = [0.0, *history]
    if pts[-1] == pts[-2]:
        return
    s = float(np.sign(pts[-1] - pts[-2]))
    r = history[-1]
    pre = _refine(history, dy)
    f_pre, _ = _drive(P, pre)
    if s * f_pre[-1] <= 0.05 * P[hy.P_FY]:
        # (a point at almost zero force: the reload towards it would be flatter than K3, runs
        # at K3 instead, rises above the point's force before reaching it and forgets it)
        return
    loop = _refine([r - s * back, r], dy, start=r)[1:]
    onward = _refine([r + s * ahead], dy, start=r)[1:]
    f_plain, _ = _drive(P, np.concatenate([pre, onward]))
    f_exc, _ = _drive(P, np.concatenate([pre, loop, onward]))
    tol = 1e-9 * P[hy.P_FY]
    assert abs(f_exc[pre.size + loop.size - 1] - f_pre[-1]) <= tol  # back at R: f(R)
    np.testing.assert_allclose(f_exc[-onward.size :], f_plain[-onward.size :], rtol=0, atol=tol)


def test_standard_deep_nesting():
    """Loops nested NMEM deep on each side after a yield excursion (turning points shrinking
    towards zero, then growing back out): the memory fills up exactly, every loop closes at
    its own reversal point on the way out, and the whole closed path dissipates. Two levels
    deeper, each side's oldest points are dropped (the path then passes them on the line to
    the peak), and the response stays finite and inside the envelope."""
    P = _params("standard", 0.5, 1.2)
    nm = hy.NMEM
    amps = list(np.round(np.linspace(5.0, 0.5, nm + 1), 2))  # on the sub-step grid; 5.0: peak
    inward = [v for a in amps for v in (a, -a + 0.1)]  # R+_1, R-_1, R+_2, ... (nested)
    turns = [-6.0, *inward, 6.0]
    d = _refine(turns, P[hy.P_DY])
    S = np.empty(hy.NSTATE)
    T = np.empty(hy.NSTATE)
    hy.init_state(P, S)
    deepest = 0.0
    for x in d:
        hy.trial(P, S, T, x)
        hy.commit(S, T)
        deepest = max(deepest, S[hy.S_NUP], S[hy.S_NUN])
    assert deepest == nm
    # the last leg (from the innermost negative point out to +6 d_y) passes each positive
    # reversal point with its recorded force: the loops closed in turn
    for j, a in enumerate(amps):
        f_rec = _force_at(P, turns, a, 1 + 2 * j)
        assert _force_at(P, turns, a, len(turns) - 1) == pytest.approx(f_rec, abs=1e-9)
    work, tol = _closed_work(P, [-6.0, 5.0], [*inward[1:], 5.0])
    assert work >= -tol
    # two levels too deep: no failure, force within the skeleton envelope
    deeper = [-6.0, *[v for a in np.linspace(5.0, 0.5, nm + 3) for v in (a, -a + 0.1)], 6.0]
    f2, _ = _drive(P, _refine(deeper, P[hy.P_DY]))
    assert np.all(np.isfinite(f2)) and np.max(np.abs(f2)) <= P[hy.P_FM] * 1.01


@settings(max_examples=15, deadline=None, database=None)
@given(
    kind=st.sampled_from(["standard", "bilinear", "linear"]),
    T=st.floats(min_value=0.2, max_value=2.0),
    period=st.floats(min_value=0.2, max_value=3.0),
    amp=st.floats(min_value=50.0, max_value=1500.0),
    damping=st.floats(min_value=0.0, max_value=0.1),
)
def test_energy_balance_of_a_run(kind, T, period, amp, damping):
    """input = kinetic + damped + hysteretic within 1 % of the input (Result.energy), and each
    term agrees within 1 % of the input with an independent time quadrature of the recorded
    history: E_in = -int M ag v dt, E_d = int c v^2 dt, E_h = int f v dt, E_k = M v_end^2 / 2.
    """
    s = Structure(T_eq=T, w_s=120.0, hysteresis=kind, damping=damping)
    m = Motion.sine(period, amp, cycles=6)
    res = run_simplified(s, m, record=True)
    assert res.status == "ok"
    e = res.energy
    assert e["input"] > 0
    assert abs(e["input"] - e["kinetic"] - e["damping"] - e["hysteretic"]) <= 0.01 * e["input"]
    assert e["error"] <= 0.01
    h = res.history
    ag = m.resampled(res.dt)[: h["t"].size]
    v = h["vel"]

    def integral(y):
        return float(np.sum(0.5 * (y[1:] + y[:-1])) * res.dt)

    e_in = integral(-s.M * ag * v)
    e_d = integral(s.c * v * v)
    e_h = integral(h["force"] * v)
    e_k = 0.5 * s.M * v[-1] ** 2
    tol = 0.01 * e["input"]
    assert abs(e_in - e_k - e_d - e_h) <= tol
    assert e["input"] == pytest.approx(e_in, abs=tol)
    assert e["damping"] == pytest.approx(e_d, abs=tol)
    assert e["hysteretic"] == pytest.approx(e_h, abs=tol)
    assert e["kinetic"] == pytest.approx(e_k, abs=tol)
    assert e["hysteretic"] >= -1e-9 * e["input"]  # stored + dissipated, never negative


def test_drive_matches_trial_commit():
    """drive() is trial/commit point by point; trial does not touch the committed state."""
    P = _params("standard", 0.5, 1.2)
    d = _refine([3.0, -2.0, 1.0, -5.0], P[hy.P_DY])
    f, k = _drive(P, d)
    S = np.empty(hy.NSTATE)
    T = np.empty(hy.NSTATE)
    hy.init_state(P, S)
    for i in range(d.size):
        before = S.copy()
        fi, ki = hy.trial(P, S, T, d[i] + 0.3 * P[hy.P_DY])  # a rejected trial
        np.testing.assert_array_equal(S, before)
        fi, ki = hy.trial(P, S, T, d[i])
        hy.commit(S, T)
        assert fi == f[i] and ki == k[i]
    assert S[hy.S_D] == d[-1] and S[hy.S_F] == f[-1]


def test_standard_rules_by_hand():
    """Rules 1-4 on a short path, against values worked out by hand (units d_y, P_y, K1).

    k_hy = 0.5, k_hmax = 0.6: K2 = 0.1, d_m = 3, P_m = 1.2.
    0 -> 2 (skeleton), -> -0.5 (unload, zero crossing, reload to the virgin negative yield
    point), -> 1 (unload K1, reload aimed at the positive peak), -> -2 (unload, aimed first at
    the negative last unloading point (-0.5), then the yield point, then the skeleton).
    """
    P = _params("standard", 0.5, 1.2)
    dy, fy = P[hy.P_DY], P[hy.P_FY]
    turns = [2.0, -0.5, 1.0, -2.0]
    d = _refine(turns, dy)
    f, _ = _drive(P, d)
    x = d / dy
    y = f / fy

    def at(value, leg):
        """Force at displacement ``value`` on leg ``leg`` (0-based) of the path."""
        pts = [0.0, *turns]
        ends = np.cumsum(
            [int(np.ceil(abs(b - a) / H)) for a, b in zip(pts[:-1], pts[1:], strict=True)]
        )
        lo = 0 if leg == 0 else ends[leg - 1]
        seg = slice(lo, ends[leg] + 1)
        i = int(np.argmin(np.abs(x[seg] - value)))
        assert abs(x[seg][i] - value) < 1e-9
        return y[seg][i]

    assert at(2.0, 0) == pytest.approx(1.1)  # rule 1: K2 beyond yield
    ku_pos = 2.0**-0.4  # rule 2, from d_max = 2
    dz = 2.0 - 1.1 / ku_pos
    assert at(1.0, 1) == pytest.approx(1.1 - ku_pos * 1.0)
    kr = 1.0 / (dz + 1.0)  # rule 3: aimed at the virgin negative yield point (-1, -1)
    assert at(0.0, 1) == pytest.approx(-kr * dz)
    f_un = -kr * (dz + 0.5)
    assert at(-0.5, 1) == pytest.approx(f_un)
    dz2 = -0.5 - f_un / 1.0  # rule 2 from the unyielded negative side: K1
    k_peak = 1.1 / (2.0 - dz2)  # rule 3: aimed at the positive peak (2, 1.1)
    assert at(0.5, 2) == pytest.approx(k_peak * (0.5 - dz2))
    f_up = k_peak * (1.0 - dz2)
    assert at(1.0, 2) == pytest.approx(f_up)
    dz3 = 1.0 - f_up / ku_pos
    k_u = -f_un / (dz3 + 0.5)  # rule 4: aimed at the last unloading point (-0.5, f_un)
    assert at(-0.25, 3) == pytest.approx(-k_u * (dz3 + 0.25))
    assert at(-0.5, 3) == pytest.approx(f_un)
    assert at(-0.75, 3) == pytest.approx(f_un - (1.0 + f_un) * 0.5)  # then towards (-1, -1)
    assert at(-2.0, 3) == pytest.approx(-1.1)  # rule 1 on the negative side
