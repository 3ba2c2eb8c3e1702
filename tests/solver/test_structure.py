"""Structure: derived values per docs/architecture.md §4.1 and clear errors for bad parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import Structure
from solver import hysteresis as hy
from solver.units import G


def test_derived_values():
    s = Structure(T_eq=0.7, w_s=200.0, k_hy=0.4, k_hmax=0.55, damping=0.05)
    W = 200.0 * 25.0 * 1e3 + 446e3
    assert s.W_s + s.W_t == pytest.approx(W)
    assert s.M == pytest.approx(W / G)
    assert s.K1 == pytest.approx(W / G * (2 * math.pi / 0.7) ** 2)
    assert s.K2 == pytest.approx(s.K1 / 10)
    assert s.K3 == pytest.approx(s.K1 * 1e-3)
    assert s.P_y == pytest.approx(0.4 * W)
    assert s.P_m == pytest.approx(0.55 * W)
    assert s.d_y == pytest.approx(s.P_y / s.K1)
    assert s.d_m == pytest.approx(s.d_y + (s.P_m - s.P_y) / s.K2)
    assert s.c == pytest.approx(2 * 0.05 * (2 * math.pi / 0.7) * W / G)


def test_params_layout_matches_structure():
    s = Structure(T_eq=1.2, w_s=150.0, hysteresis="bilinear")
    P = s.hysteresis_params()
    assert P.shape == (hy.NPARAM,)
    assert P[hy.P_CODE] == hy.BILINEAR
    assert P[hy.P_K1] == pytest.approx(s.K1)
    assert P[hy.P_K2] == pytest.approx(s.K2)
    assert P[hy.P_K3] == pytest.approx(s.K3)
    assert P[hy.P_FY] == pytest.approx(s.P_y)
    assert P[hy.P_DY] == pytest.approx(s.d_y)
    assert P[hy.P_FM] == pytest.approx(s.P_m)
    assert P[hy.P_DM] == pytest.approx(s.d_m)
    assert P[hy.P_ALPHA] == pytest.approx(0.4)
    for name, code in hy.CODES.items():
        assert Structure(1.0, 100.0, hysteresis=name).hysteresis_params()[hy.P_CODE] == code


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
@pytest.mark.parametrize("field,unit", [("T_eq", "s"), ("w_s", "kN/m")])
def test_non_positive_period_or_weight(field, unit, value):
    kwargs = {"T_eq": 1.0, "w_s": 100.0, field: value}
    with pytest.raises(ValueError, match=rf"^{field}: .*> 0 {unit}"):
        Structure(**kwargs)


def test_k_hmax_below_k_hy():
    with pytest.raises(ValueError, match=r"^k_hmax: 0\.4; must be >= k_hy = 0\.5"):
        Structure(1.0, 100.0, k_hy=0.5, k_hmax=0.4)
    Structure(1.0, 100.0, k_hy=0.5, k_hmax=0.5)  # equal is allowed


@pytest.mark.parametrize("kind", ["Standard", "takeda", "", "elastic"])
def test_unknown_hysteresis(kind):
    with pytest.raises(
        ValueError, match=r"^hysteresis: unknown type .*allowed: standard, bilinear"
    ):
        Structure(1.0, 100.0, hysteresis=kind)
    with pytest.raises(ValueError, match=r"^hysteresis: unknown type .*allowed: linear"):
        hy.make_params(kind, 1.0, 1.0, 1.0)


def test_other_fields():
    with pytest.raises(ValueError, match=r"^damping: .*\[0, 1\)"):
        Structure(1.0, 100.0, damping=-0.01)
    with pytest.raises(ValueError, match=r"^damping: .*\[0, 1\)"):
        Structure(1.0, 100.0, damping=1.0)
    with pytest.raises(ValueError, match=r"^k_hy: .*> 0"):
        Structure(1.0, 100.0, k_hy=0.0)
    with pytest.raises(ValueError, match=r"^length: .*> 0 m"):
        Structure(1.0, 100.0, length=0.0)
    with pytest.raises(ValueError, match=r"^train_weight_kN: .*>= 0 kN"):
        Structure(1.0, 100.0, train_weight_kN=-1.0)
    with pytest.raises(ValueError, match="P_m >= P_y"):
        hy.make_params("standard", 1.0, 2.0, 1.0)


def test_frozen():
    s = Structure(1.0, 100.0)
    with pytest.raises(AttributeError):
        s.T_eq = 2.0  # type: ignore[misc]
    assert np.isfinite(s.hysteresis_params()).all()
