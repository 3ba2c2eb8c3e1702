"""The paper's qualitative findings (Figs. 6b and 8) on a reduced Table 1 grid.

Grid: T_eq 0.5 / 1.0 s x w_s 18 / 350 kN/m (k_hy 0.5, k_hmax 0.6, standard hysteresis), ten sine
periods geometrically spaced over 0.2-8.0 s at 50 and 1000 gal (the paper's sine shape), and
the L1 design motions on G1 and G3; detailed model with the car kept on the track as in the paper
(``keep_on_track=True``, docs/architecture.md §4.7), simplified model as the reference. The full
study is the bundled ``paper-table1`` example; its comparison with the paper is
docs/reproduction.md.

Findings asserted (paper §3.2-3.3; docs/architecture.md §6):

1. the correlation coefficient of the detailed and simplified displacement spectra is near 1
   (>= 0.95) at 1000 gal for light and heavy decks;
2. at 50 gal it is lower for the light deck (18 kN/m) than for the heavy one (350 kN/m) and than
   at 1000 gal;
3. the L1 displacement ratio simplified / detailed is above 1, and larger for w_s = 18 kN/m than
   for 350 kN/m at the same T_eq.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver import Motion, Structure, design_motions, run_detailed, run_simplified
from solver.metrics import correlation

T_EQS = (0.5, 1.0)  # s
W_SS = (18.0, 350.0)  # kN/m
AMPS = (50.0, 1000.0)  # gal
PERIODS = tuple(float(p) for p in np.geomspace(0.2, 8.0, 10))  # s
L1 = ("L1/G1", "L1/G3")


def _peaks(st: Structure, m: Motion) -> tuple[float, float]:
    det = run_detailed(st, m, keep_on_track=True)
    assert det.status in ("ok", "wheel_unloaded"), (st, m.name, det.status)
    simp = run_simplified(st, m)
    assert simp.status == "ok"
    return float(det.max_disp_m), float(simp.max_disp_m)


@pytest.fixture(scope="module")
def grid() -> dict:
    """{(T_eq, w_s): {"corr": {amp: r}, "ratio": {L1 name: simplified / detailed}}}."""
    sines = {(a, p): Motion.sine(p, a) for a in AMPS for p in PERIODS}
    design = {name: design_motions.get(name) for name in L1}
    out: dict = {}
    for T_eq in T_EQS:
        for w_s in W_SS:
            st = Structure(T_eq=T_eq, w_s=w_s, k_hy=0.5, k_hmax=0.6)
            corr = {}
            for a in AMPS:
                pk = [_peaks(st, sines[(a, p)]) for p in PERIODS]
                corr[a] = correlation([d for d, _ in pk], [s for _, s in pk])
            ratio = {}
            for name, m in design.items():
                d, s = _peaks(st, m)
                ratio[name] = s / d
            out[(T_eq, w_s)] = {"corr": corr, "ratio": ratio}
    return out


@pytest.mark.parametrize("T_eq", T_EQS)
@pytest.mark.parametrize("w_s", W_SS)
def test_correlation_near_one_at_1000_gal(grid, T_eq, w_s):
    r = grid[(T_eq, w_s)]["corr"][1000.0]
    assert r >= 0.95, r


@pytest.mark.parametrize("T_eq", T_EQS)
def test_correlation_lower_for_light_decks_at_50_gal(grid, T_eq):
    light = grid[(T_eq, 18.0)]["corr"]
    heavy = grid[(T_eq, 350.0)]["corr"]
    assert light[50.0] < heavy[50.0] - 0.02, (light, heavy)
    assert light[50.0] < light[1000.0] - 0.02, light


@pytest.mark.parametrize("T_eq", T_EQS)
def test_L1_ratio_above_one_and_larger_for_light_decks(grid, T_eq):
    light = grid[(T_eq, 18.0)]["ratio"]
    heavy = grid[(T_eq, 350.0)]["ratio"]
    for name in L1:
        assert light[name] > 1.0, (name, light)
        assert heavy[name] > 1.0, (name, heavy)
    assert np.mean(list(light.values())) > np.mean(list(heavy.values())), (light, heavy)
