"""Spectrum tools (solver.spectrum): pseudo values and the constant-ductility spectrum."""

from __future__ import annotations

import numpy as np
import pytest

from solver import records, spectrum
from solver.motion import Motion
from solver.units import G

AT2 = "RSN6_IMPVALL.I_I-ELC180-hor1.AT2"
PERIODS = np.array([0.2, 0.5, 1.0, 2.0])


@pytest.fixture(scope="module")
def elcentro(test_data) -> Motion:
    return records.read(test_data / AT2)


def test_pseudo_values(elcentro):
    s = spectrum.of_motion(elcentro, PERIODS, 0.05)
    w = 2 * np.pi / PERIODS
    np.testing.assert_allclose(s.psa, w**2 * s.sd)
    np.testing.assert_allclose(s.psv, w * s.sd)
    # at 5 % damping the absolute acceleration and the pseudo-acceleration differ by a few %
    np.testing.assert_allclose(s.sa, s.psa, rtol=0.03)
    np.testing.assert_allclose(s.sa_gal, s.sa * 100)


def test_ductility_one_is_elastic(elcentro):
    s = spectrum.constant_ductility(elcentro.acc, elcentro.dt, PERIODS, 1.0)
    e = spectrum.elastic(elcentro.acc, elcentro.dt, PERIODS, 0.05)
    np.testing.assert_allclose(s.k_hy, e.psa / G, rtol=0.01)
    np.testing.assert_allclose(s.k_hy, e.sa / G, rtol=0.03)
    np.testing.assert_allclose(s.achieved, 1.0)


def test_strength_decreases_with_ductility(elcentro):
    ks = []
    for mu in (1.0, 2.0, 4.0, 8.0):
        s = spectrum.constant_ductility(elcentro.acc, elcentro.dt, PERIODS, mu, rtol=1e-3)
        # the bisection brackets the largest strength reaching mu: achieved >= mu, and close
        assert np.all(s.achieved >= mu - 1e-9)
        assert np.all(s.achieved <= mu * 1.02)
        np.testing.assert_allclose(s.disp_m, s.achieved * s.k_hy * G / (2 * np.pi / PERIODS) ** 2)
        ks.append(s.k_hy)
    ks = np.array(ks)
    assert np.all(np.diff(ks, axis=0) < 0), ks
    # long period: the equal-displacement rule holds roughly (k ~ k_el / mu at mu = 2, T = 2 s)
    assert ks[1, 3] == pytest.approx(ks[0, 3] / 2, rel=0.15)


def test_bilinear_and_bad_input(elcentro):
    s = spectrum.constant_ductility(elcentro.acc, elcentro.dt, [1.0], 3.0, hysteresis="bilinear")
    assert 0 < s.k_hy[0] < s.k_elastic[0]
    with pytest.raises(ValueError, match="ductility"):
        spectrum.constant_ductility(elcentro.acc, elcentro.dt, [1.0], 0.5)
    with pytest.raises(ValueError, match="hysteresis: unknown type 'takeda'"):
        spectrum.constant_ductility(elcentro.acc, elcentro.dt, [1.0], 2.0, hysteresis="takeda")
    with pytest.raises(ValueError, match="periods"):
        spectrum.constant_ductility(elcentro.acc, elcentro.dt, [-1.0], 2.0)
    with pytest.raises(ValueError, match="k_hmax_ratio"):
        spectrum.constant_ductility(elcentro.acc, elcentro.dt, [1.0], 2.0, k_hmax_ratio=0.9)


def test_sa_only_equals_elastic(elcentro):
    p = np.geomspace(0.04, 5.0, 37)
    np.testing.assert_allclose(
        spectrum.sa_only(elcentro.acc, elcentro.dt, p),
        spectrum.elastic(elcentro.acc, elcentro.dt, p).sa,
        rtol=1e-12,
    )
