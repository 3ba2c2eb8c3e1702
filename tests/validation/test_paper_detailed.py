"""Validation of the detailed model against the paper (docs/architecture.md §6; paper §3.1,
Figs. 5 and 7).

These are behaviours of the calibrated default vehicle (docs/calibration.md), not identities:
the thresholds are the paper's statements, the numbers are computed here.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver import Motion, Structure, cyclic, pushover, run_detailed, run_simplified


@pytest.fixture(scope="module")
def push():
    return pushover()


@pytest.fixture(scope="module")
def cyc():
    return cyclic()


def _secant(curve, k1, k2):
    k, y = curve.coefficient, curve.rel_disp_carbody
    i1 = int(np.flatnonzero(k >= k1)[0])
    i2 = int(np.flatnonzero(k >= k2)[0])
    return (k[i2] - k[i1]) / (y[i2] - y[i1])


def test_pushover_wheel_unloading_and_two_break_points(push):
    p = push
    assert p.status == "wheel_unloaded"
    assert 0.58 <= p.k_unload <= 0.72
    # break points: lateral stopper first, vertical (bolster) stopper second, both before
    # the wheel unloads
    assert 0.0 < p.k_lateral_stopper < p.k_vertical_stopper < p.k_unload
    kl, kv = p.k_lateral_stopper, p.k_vertical_stopper
    before_l = _secant(p, 0.2 * kl, 0.9 * kl)
    after_l = _secant(p, 1.3 * kl, 0.2)
    before_v = _secant(p, kv - 0.1, kv - 0.01)
    after_v = _secant(p, kv + 0.02, min(kv + 0.15, p.k_unload - 0.01))
    assert after_l > 2.0 * before_l  # the carbody-truck stiffness jumps at the stopper
    assert after_v > 1.15 * before_v
    # carbody displaces most, the truck less; the wheelset stays within gap + rail spring
    i = int(np.argmax(np.abs(p.coefficient)))
    assert p.rel_disp_carbody[i] > p.rel_disp_truck[i] > p.rel_disp_wheelset[i] > 0.005
    assert p.rel_disp_wheelset[i] < 0.010


def test_cyclic_unloading_near_0_6_on_both_sides(cyc, push):
    c = cyc
    assert 0.55 <= c.k_unload_pos <= 0.70
    assert 0.55 <= c.k_unload_neg <= 0.70
    # the skeleton is that of the pushover (paper: cyclic loading does not change it)
    assert abs(c.k_unload_pos - push.k_unload) < 0.03


def test_cyclic_friction_loop_inside_the_flange_gap(cyc):
    c = cyc
    w, k, t = c.rel_disp_wheelset, c.coefficient, c.t
    gap = 0.005
    n_loops = 0
    for n in range(int(t[-1] // 20.0)):
        sel = (t >= 20.0 * n) & (t < 20.0 * (n + 1))
        wmax = np.abs(w[sel]).max()
        if wmax >= gap:
            continue
        area = abs(np.trapezoid(k[sel], w[sel]))  # coefficient x m: dissipated work / weight
        box = (2 * np.abs(k[sel]).max()) * (2 * wmax)
        assert area > 0.1 * box, (n, area, box)
        n_loops += 1
    assert n_loops >= 1


@pytest.fixture(scope="module")
def light():
    st = Structure(T_eq=0.5, w_s=18.0)
    return {
        (a, T): run_detailed(st, Motion.sine(T, a))
        for a, T in ((200.0, 0.5), (200.0, 1.3), (1000.0, 0.5))
    }


@pytest.mark.parametrize("T_in", [0.5, 1.3])
def test_light_deck_200gal_flange_above_30kN_creep_below_19_6kN(light, T_in):
    r = light[(200.0, T_in)]
    assert r.max_flange_force_N > 30e3
    assert r.max_creep_force_N <= 19.6e3
    assert r.status in ("ok", "wheel_unloaded")


def test_light_deck_1000gal_flange_above_100kN(light):
    r = light[(1000.0, 0.5)]
    assert r.max_flange_force_N > 100e3


@pytest.mark.parametrize("T_eq, T_in", [(0.5, 0.5), (1.0, 1.0), (1.0, 2.0)])
def test_heavy_deck_1000gal_simplified_and_detailed_within_10_percent(T_eq, T_in):
    # the paper keeps the car on the track; with lift-off allowed the car overturns here
    st = Structure(T_eq=T_eq, w_s=350.0)
    m = Motion.sine(T_in, 1000.0)
    det = run_detailed(st, m, keep_on_track=True)
    simp = run_simplified(st, m)
    assert det.status in ("ok", "wheel_unloaded")
    assert abs(simp.max_disp_m / det.max_disp_m - 1.0) < 0.10


def test_fig7_orderings_of_structure_displacement(light):
    # paper Fig. 7: simplified > detailed in (a) 200 gal and (c) 1000 gal at T_in = T_eq,
    # detailed > simplified in (b) 200 gal at T_in = 1.3 s
    st = Structure(T_eq=0.5, w_s=18.0)
    for (a, T), det in light.items():
        simp = run_simplified(st, Motion.sine(T, a))
        if T == 0.5:
            assert simp.max_disp_m > det.max_disp_m
        else:
            assert det.max_disp_m > simp.max_disp_m
