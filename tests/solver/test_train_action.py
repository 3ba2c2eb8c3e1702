"""The participating train-mass fraction alpha* (solver.train_action, issue 13).

The simplified model with mass M_s + alpha M_t (run_simplified's ``train_mass_fraction``), the
search for alpha* on the real model (a known answer over a small grid of structures and sines,
a no-root case, several roots) and on synthetic peak functions (the root bracketing, near
misses between grid points, tangent roots, jumps, diverged runs), and the store's summary.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

import solver
from solver import Motion, Structure, run_simplified
from solver import simplified as sp
from solver import train_action as ta
from solver.train_action import TrainAction, alpha_star, search

SUMMARY_KEYS = {
    "alpha_star",
    "alpha_status",
    "alpha_roots",
    "alpha_residual",
    "alpha_nearest",
    "alpha_grid",
    "alpha_grid_ratio",
    "ratio_alpha_1",
    "ratio_alpha_0_3",
    "ratio_alpha_0",
    "alpha_runs",
}


def short_sine(period: float, amplitude_gal: float) -> Motion:
    """A short version of the paper's sine: 5 cycles, 2 s of free vibration."""
    return Motion.sine(period, amplitude_gal, cycles=5, free_vibration=2.0)


# ---------------------------------------------------------------- run_simplified's alpha


def test_fraction_one_is_todays_run_bitwise():
    s = Structure(T_eq=0.5, w_s=100.0)
    m = Motion.sine(0.5, 1000.0)
    ref = run_simplified(s, m, record=True)
    new = run_simplified(s, m, record=True, train_mass_fraction=1.0)
    assert new.summary() == ref.summary()
    for k in ref.history:
        assert np.array_equal(new.history[k], ref.history[k])
    assert sp.participating_mass(s, 1.0) == s.M


def test_fraction_zero_is_the_bare_structure_mass():
    """alpha = 0: the kernel integrates M_s, with the skeleton and the dashpot of 100 % train."""
    s = Structure(T_eq=0.6, w_s=180.0, hysteresis="linear")
    res = run_simplified(s, Motion.sine(0.5, 300.0), record=True, train_mass_fraction=0.0)
    h = res.history
    acc = h["acc_abs"]
    # M acc_abs + c v + f = 0 with the structure's c (2 zeta omega (M_s + M_t)) and K1
    m_fit = -float(np.dot(acc, s.c * h["vel"] + h["force"]) / np.dot(acc, acc))
    assert m_fit == pytest.approx(s.M_s, rel=1e-6)
    np.testing.assert_allclose(h["force"], s.K1 * h["disp"], rtol=1e-12, atol=1e-9)
    assert res.energy["kinetic"] == pytest.approx(0.5 * s.M_s * h["vel"][-1] ** 2, rel=1e-9)
    half = run_simplified(s, Motion.sine(0.5, 300.0), record=True, train_mass_fraction=0.5)
    a = half.history["acc_abs"]
    m_half = -float(np.dot(a, s.c * half.history["vel"] + half.history["force"]) / np.dot(a, a))
    assert m_half == pytest.approx(s.M_s + 0.5 * s.M_t, rel=1e-6)


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, -math.inf])
def test_bad_fraction_raises(bad):
    s = Structure(T_eq=0.5, w_s=100.0)
    with pytest.raises(ValueError, match="train_mass_fraction"):
        run_simplified(s, short_sine(0.5, 200.0), train_mass_fraction=bad)


def test_peak_function_is_run_simplified():
    """alpha_star's kernel calls give run_simplified's numbers, bitwise."""
    s = Structure(T_eq=1.0, w_s=50.0)
    m = short_sine(1.2, 1000.0)
    peak = ta.simplified_peak(s, m)
    for alpha in (0.0, 0.3, 0.77, 1.0, 2.0):
        assert peak(alpha) == run_simplified(s, m, train_mass_fraction=alpha).max_disp_m
    with pytest.raises(ValueError, match="train_mass_fraction"):
        peak(-1.0)


# ---------------------------------------------------------------- alpha* on the real model

KNOWN_CASES = list(
    itertools.product(
        [0.5, 1.0, 2.0],  # T_eq, s
        [18.0, 100.0, 350.0],  # w_s, kN/m
        [0.6, 1.0, 1.3],  # input period / T_eq
        [200.0, 1000.0],  # gal
    )
)


def _sign_changes_below(peak, target: float, alpha: float, step: float = 0.0025) -> list[float]:
    """Where peak - target changes sign on a fine grid of [0, alpha - step]."""
    grid = np.arange(0.0, alpha - step, step)
    f = np.array([peak(a) - target for a in grid])
    return [float(grid[i]) for i in np.flatnonzero(f[:-1] * f[1:] < 0)]


def test_alpha_star_recovers_a_known_answer():
    """With the target from a simplified run at alpha = 0.4, alpha* = 0.4 +- 1e-3.

    peak(alpha) is often not monotonic (near resonance, and after yielding), so a case may
    have several roots: then 0.4 is one of them, or, where peak(alpha) wiggles by ~1e-4
    around the target (T_in = T_eq at 200 gal, w_s = 100: every alpha of 0.3-0.5 is within
    0.13 %), the kept root is a smaller one. Such a case is accepted only if the kept root is
    a real one (its residual below 1e-4 and peak - target changes sign across it) and no sign
    change lies below it on a 0.0025 grid: alpha* is then the smallest root, as defined.
    """
    counts = {"one_root": 0, "several_roots": 0, "smaller_root": 0}
    for T, w, ratio, amp in KNOWN_CASES:
        s = Structure(T_eq=T, w_s=w)
        m = short_sine(ratio * T, amp)
        target = run_simplified(s, m, train_mass_fraction=0.4).max_disp_m
        r = alpha_star(s, m, target)
        case = (T, w, ratio, amp, r.status, r.roots)
        assert r.status in ("one_root", "several_roots"), case
        assert r.alpha_star == r.roots[0] == r.nearest_alpha, case
        assert abs(r.residual) < 1e-3, case
        assert r.residual == pytest.approx(
            run_simplified(s, m, train_mass_fraction=r.alpha_star).max_disp_m / target - 1,
            abs=1e-15,
        )
        if r.status == "one_root":
            assert r.alpha_star == pytest.approx(0.4, abs=1e-3), case
        elif any(abs(x - 0.4) <= 1e-3 for x in r.roots):
            assert r.alpha_star <= 0.4 + 1e-3, case
        else:  # a smaller root was kept (see the docstring)
            counts["smaller_root"] += 1
            assert r.alpha_star < 0.4 and abs(r.residual) < 1e-4, case
            peak = ta.simplified_peak(s, m)
            lo, hi = peak(r.alpha_star - 2 * ta.X_TOL), peak(r.alpha_star + 2 * ta.X_TOL)
            assert (lo - target) * (hi - target) <= 0, case
            assert _sign_changes_below(peak, target, r.alpha_star) == [], case
        counts[r.status] += 1
    # most cases have the one answer; a few smaller roots at most
    assert counts["one_root"] >= len(KNOWN_CASES) // 2
    assert counts["smaller_root"] <= 3, counts


def test_no_root_is_reported_with_the_nearest_alpha():
    s = Structure(T_eq=0.5, w_s=18.0)
    m = short_sine(0.5, 200.0)
    peaks = {a: run_simplified(s, m, train_mass_fraction=a).max_disp_m for a in ta.grid(2.0)}
    for target in (10 * max(peaks.values()), 0.1 * min(peaks.values())):
        r = alpha_star(s, m, target)
        assert r.status == "no_root" and r.alpha_star is None and r.roots == ()
        best = min(peaks, key=lambda a: abs(peaks[a] - target))
        # the best grid point, or a probed alpha near it (an interior maximum) that is better
        nearest = run_simplified(s, m, train_mass_fraction=r.nearest_alpha).max_disp_m
        assert r.residual == nearest / target - 1
        assert abs(nearest - target) <= abs(peaks[best] - target)
        assert abs(r.nearest_alpha - best) <= 0.25
        assert abs(r.residual) > 0.5
        assert r.summary()["alpha_star"] is None
        assert r.summary()["alpha_status"] == "no_root"


def test_several_roots_on_the_real_model():
    """A light deck just beyond resonance at 1000 gal: peak(alpha) rises and falls, and three
    alphas give the target; the smallest is kept and every root is a sign change."""
    s = Structure(T_eq=0.5, w_s=18.0)
    m = short_sine(0.65, 1000.0)
    target = run_simplified(s, m, train_mass_fraction=0.4).max_disp_m
    r = alpha_star(s, m, target)
    assert r.status == "several_roots"
    assert len(r.roots) >= 3 and list(r.roots) == sorted(r.roots)
    assert r.alpha_star == r.roots[0] == pytest.approx(0.4, abs=1e-3)
    assert r.roots[-1] > 1.0  # well separated roots, not a numerical wiggle
    peak = ta.simplified_peak(s, m)
    for root in r.roots:
        lo, hi = peak(root - 2 * ta.X_TOL), peak(root + 2 * ta.X_TOL)
        assert (lo - target) * (hi - target) <= 0, root
    # the grid shows it: the ratio goes above and below 1 more than once
    signs = np.sign(np.array(r.grid_ratio) - 1)
    assert np.count_nonzero(np.diff(signs)) >= 3
    assert r.summary()["alpha_roots"] == list(r.roots)


def test_ratios_at_the_standards_choices():
    s = Structure(T_eq=1.0, w_s=50.0)
    m = short_sine(1.2, 1000.0)
    target = run_simplified(s, m).max_disp_m * 1.05
    r = alpha_star(s, m, target)
    for alpha, ratio in ((1.0, r.ratio_alpha_1), (0.3, r.ratio_alpha_0_3), (0.0, r.ratio_alpha_0)):
        assert ratio == run_simplified(s, m, train_mass_fraction=alpha).max_disp_m / target
        assert r.grid_ratio[r.grid.index(alpha)] == ratio
    assert r.ratio_alpha_1 == pytest.approx(1 / 1.05)


def test_runs_are_counted_and_cached(monkeypatch):
    """n_runs is the number of kernel calls, one per distinct alpha."""
    calls = []
    kernel = sp.sdof_kernel

    def counting(*args):
        calls.append(args[2])
        return kernel(*args)

    monkeypatch.setattr(sp, "sdof_kernel", counting)
    s = Structure(T_eq=1.0, w_s=100.0)
    m = short_sine(1.3, 200.0)
    target = run_simplified(s, m, train_mass_fraction=0.8).max_disp_m
    calls.clear()
    r = alpha_star(s, m, target)
    assert r.n_runs == len(calls) == len(set(calls))
    assert len(ta.grid(2.0)) < r.n_runs <= len(ta.grid(2.0)) + 12


def test_diverged_runs_on_the_real_model(monkeypatch):
    """Every run diverges (one Newton evaluation a step): nothing usable, said so."""
    monkeypatch.setattr(sp, "MAX_ITER", 1)
    s = Structure(T_eq=0.5, w_s=100.0)
    m = short_sine(0.5, 1000.0)
    r = alpha_star(s, m, 0.1)
    assert r.status == "no_root" and r.alpha_star is None
    assert math.isnan(r.residual) and math.isnan(r.nearest_alpha)
    assert all(math.isnan(x) for x in r.grid_ratio)
    assert set(r.diverged) >= set(r.grid)
    summary = r.summary()
    assert summary["alpha_residual"] is None and summary["alpha_nearest"] is None
    assert summary["alpha_grid_ratio"] == [None] * len(r.grid)
    json.dumps(summary, allow_nan=False)


def test_bad_arguments_raise():
    s = Structure(T_eq=0.5, w_s=100.0)
    m = short_sine(0.5, 200.0)
    for target in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="target_disp_m"):
            alpha_star(s, m, target)
    for alpha_max in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError, match="alpha_max"):
            alpha_star(s, m, 0.01, alpha_max=alpha_max)
    for rel_tol in (0.0, 0.5, math.nan):
        with pytest.raises(ValueError, match="rel_tol"):
            alpha_star(s, m, 0.01, rel_tol=rel_tol)
    with pytest.raises(ValueError, match="dt"):
        alpha_star(s, m, 0.01, dt=-1.0)


def test_exported():
    assert solver.alpha_star is alpha_star and solver.TrainAction is TrainAction


# ---------------------------------------------------------------- the search on synthetic peaks


def test_grid():
    assert ta.grid(2.0) == (0.0, 0.15, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)
    for alpha_max in (0.5, 1.0, 3.0, 10.0):
        g = ta.grid(alpha_max)
        assert g[0] == 0.0 and g[-1] == alpha_max and list(g) == sorted(set(g))
        assert 0.3 in g and (1.0 in g) == (alpha_max >= 1.0)


def test_monotonic_one_root():
    r = search(lambda a: 1.0 + a, 1.4)
    assert r.status == "one_root" and r.alpha_star == pytest.approx(0.4, abs=ta.X_TOL)
    assert r.roots == (r.alpha_star,) and r.nearest_alpha == r.alpha_star
    assert r.residual == pytest.approx(r.alpha_star - 0.4, rel=1e-9, abs=1e-15)
    assert r.n_runs <= len(r.grid) + 4  # Brent on a straight line
    assert r.ratio_alpha_1 == pytest.approx(2.0 / 1.4)


def test_root_just_beyond_the_bound_is_not_clipped():
    r = search(lambda a: 1.0 + a, 3.1, alpha_max=2.0)
    assert r.status == "no_root" and r.alpha_star is None
    assert r.nearest_alpha == 2.0 and r.residual == pytest.approx(3.0 / 3.1 - 1)
    r = search(lambda a: 1.0 + a, 3.1, alpha_max=2.5)
    assert r.status == "one_root" and r.alpha_star == pytest.approx(2.1, abs=ta.X_TOL)
    assert r.ratio_alpha_1 == pytest.approx(2.0 / 3.1)


def test_several_roots_keep_the_smallest():
    r = search(lambda a: 1.0 + 0.1 * math.cos(math.pi * a), 1.0)
    assert r.status == "several_roots"
    assert r.roots == pytest.approx((0.5, 1.5), abs=ta.X_TOL)
    assert r.alpha_star == r.roots[0] and r.nearest_alpha == r.roots[0]


def test_a_root_on_a_grid_point_and_at_the_ends():
    r = search(lambda a: 1.0 + a, 1.3)  # exactly on the grid point 0.3
    assert r.roots == (0.3,) and r.residual == 0.0
    # within rel_tol at alpha = 0 and increasing away from it: alpha = 0 is a root
    r = search(lambda a: 1.0005 + a, 1.0)
    assert r.status == "one_root" and r.alpha_star == 0.0
    assert r.residual == pytest.approx(5e-4)
    r = search(lambda a: 1.0005 + a, 1.0, rel_tol=1e-4)
    assert r.status == "no_root" and r.nearest_alpha == 0.0


def test_a_root_pair_between_grid_points_is_probed():
    """The peak rises above the target only between grid points 0.3 and 0.5: the near miss
    at 0.3 (|F| = 0.1 %) is probed, the crossing found, both roots refined."""
    r = search(lambda a: 1.003 - 0.5 * (a - 0.39) ** 2, 1.0)
    width = math.sqrt(0.006)
    assert r.status == "several_roots"
    assert r.roots == pytest.approx((0.39 - width, 0.39 + width), abs=ta.X_TOL)
    # the same without the probe: the grid alone sees no sign change
    values = [1.003 - 0.5 * (a - 0.39) ** 2 - 1.0 for a in r.grid]
    assert all(v < 0 for v in values)


def test_tangent_roots():
    # exactly touching the target at the top: the probe lands on it
    r = search(lambda a: 1.0 - 0.5 * (a - 0.39) ** 2, 1.0)
    assert r.status == "one_root" and r.alpha_star == pytest.approx(0.39, abs=ta.X_TOL)
    # a maximum 0.05 % below the target: within rel_tol, a (tangent) root at the maximum
    r = search(lambda a: 0.9995 - 0.5 * (a - 0.39) ** 2, 1.0)
    assert r.status == "one_root" and r.alpha_star == pytest.approx(0.39, abs=2 * ta.X_TOL)
    assert r.residual == pytest.approx(-5e-4, abs=1e-6)
    # 0.5 % below: no root; the nearest alpha is the probed maximum, with its error
    r = search(lambda a: 0.995 - 0.5 * (a - 0.39) ** 2, 1.0)
    assert r.status == "no_root" and r.alpha_star is None
    assert r.nearest_alpha == pytest.approx(0.39, abs=2 * ta.X_TOL)
    assert r.residual == pytest.approx(-5e-3, abs=1e-5)


def test_a_far_miss_no_root_refines_the_nearest():
    r = search(lambda a: 0.9 - 0.5 * (a - 0.62) ** 2, 1.0)
    assert r.status == "no_root"
    assert r.nearest_alpha == pytest.approx(0.62, abs=0.01)
    assert r.residual == pytest.approx(-0.1, abs=1e-4)


def test_a_jump_is_not_a_root():
    """peak(alpha) jumps across the target (a small mass change makes the structure yield):
    the sign change is refined but no alpha matches within 1 %."""
    r = search(lambda a: 1.0 + (0.2 if a > 0.6 else -0.2), 1.0)
    assert r.status == "no_root" and r.alpha_star is None
    assert abs(r.residual) == pytest.approx(0.2)
    # a jump within 1 %: kept, with its residual
    r = search(lambda a: 1.0 + (0.004 if a > 0.6 else -0.004) + 0.001 * a, 1.0)
    assert r.status == "one_root" and r.alpha_star == pytest.approx(0.6, abs=ta.X_TOL)
    assert 0.003 < abs(r.residual) < 0.006


def test_diverged_points():
    def peak(a: float) -> float:
        return math.nan if 0.45 < a < 0.55 else 1.0 + a

    r = search(peak, 1.4)  # the grid point 0.5 diverged; the bracket is [0.3, 0.75]
    assert r.status == "one_root" and r.alpha_star == pytest.approx(0.4, abs=ta.X_TOL)
    assert 0.5 in r.diverged and math.isnan(r.grid_ratio[r.grid.index(0.5)])
    assert r.summary()["alpha_grid_ratio"][r.grid.index(0.5)] is None

    def peak2(a: float) -> float:
        return math.inf if 0.35 < a < 0.45 else 1.0 + a

    r = search(peak2, 1.4)  # the root lies where the runs diverge: that bracket gives none
    assert r.status == "no_root" and r.alpha_star is None
    assert r.diverged and all(0.35 < a < 0.45 for a in r.diverged)
    assert r.nearest_alpha == 0.3 and r.residual == pytest.approx(1.3 / 1.4 - 1)


def test_summary_keys_and_json():
    r = search(lambda a: 1.0 + 0.1 * math.cos(math.pi * a), 1.0)
    summary = r.summary()
    assert set(summary) == SUMMARY_KEYS
    assert summary["alpha_status"] == "several_roots"
    assert summary["alpha_star"] == r.alpha_star and summary["alpha_runs"] == r.n_runs
    assert summary["alpha_grid"] == list(r.grid)
    assert summary["alpha_grid_ratio"] == list(r.grid_ratio)
    assert isinstance(summary["alpha_roots"], list)
    assert json.loads(json.dumps(summary, allow_nan=False)) == summary
    for v in summary.values():
        assert v is None or type(v) in (float, int, str, list)
    # non-finite values become None
    nan = math.nan
    empty = TrainAction(
        None, "no_root", (), nan, nan, (0.0, 1.0), (nan, math.inf), nan, nan, 1.0, n_runs=2
    )
    s = empty.summary()
    assert s["alpha_star"] is None and s["alpha_residual"] is None and s["ratio_alpha_1"] is None
    assert s["alpha_grid_ratio"] == [None, None] and s["ratio_alpha_0"] == 1.0
    json.dumps(s, allow_nan=False)
