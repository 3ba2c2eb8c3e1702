"""solver.spectrum.elastic against Chopra's El Centro values (2 % damping) and closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from solver.spectrum import elastic
from solver.units import G

INCH = 0.0254
#: Chopra, Dynamics of Structures: El Centro 1940 N-S, zeta = 2 %, D in inches
CHOPRA_D_IN = {0.5: 2.67, 1.0: 5.97, 2.0: 7.46}


@pytest.fixture(scope="module")
def elcentro(test_data):
    """El Centro ground acceleration (m/s^2) and its sample interval (s)."""
    data = np.loadtxt(test_data / "elcentro_chopra.csv", delimiter=",", skiprows=1)
    dt = float(data[1, 0] - data[0, 0])
    assert dt == pytest.approx(0.02)
    return data[:, 1] * G, dt


def test_elcentro_chopra_values(elcentro):
    acc, dt = elcentro
    periods = np.array(sorted(CHOPRA_D_IN))
    sp = elastic(acc, dt, periods, damping=0.02)
    got = sp.sd / INCH
    want = np.array([CHOPRA_D_IN[p] for p in periods])
    np.testing.assert_allclose(got, want, rtol=0.01)
    # pseudo-acceleration is omega^2 D by definition
    np.testing.assert_allclose(sp.psa, (2 * np.pi / periods) ** 2 * sp.sd)


def test_vectorised_equals_scalar(elcentro):
    acc, dt = elcentro
    periods = np.array([0.3, 0.7, 1.5, 3.0])
    vec = elastic(acc, dt, periods, damping=0.05)
    for j, p in enumerate(periods):
        one = elastic(acc, dt, p, damping=0.05)
        assert one.sd[0] == pytest.approx(vec.sd[j], rel=1e-12)


def test_undamped_step_load_closed_form():
    """A constant ground acceleration a0 from rest: x(t) = -(a0/w^2)(1 - cos wt); peak 2 a0/w^2."""
    T = 1.0
    dt = 0.01
    a0 = 1.0
    acc = np.full(1001, a0)  # 10 s, covers many half-periods; the samples hit t = T/2 exactly
    sp = elastic(acc, dt, T, damping=0.0)
    w = 2 * np.pi / T
    assert sp.sd[0] == pytest.approx(2 * a0 / w**2, rel=1e-9)


def test_bad_input():
    acc = np.zeros(10)
    with pytest.raises(ValueError, match="dt"):
        elastic(acc, 0.0, 1.0)
    with pytest.raises(ValueError, match="periods"):
        elastic(acc, 0.01, [1.0, -1.0])
    with pytest.raises(ValueError, match="damping"):
        elastic(acc, 0.01, 1.0, damping=1.0)
    with pytest.raises(ValueError, match="finite"):
        elastic(np.array([0.0, np.nan, 0.0]), 0.01, 1.0)
    with pytest.raises(ValueError, match="at least 2"):
        elastic(np.zeros(1), 0.01, 1.0)
