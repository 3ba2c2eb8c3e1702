"""solver.metrics: displacement response spectra over sine suites, correlation and ratio."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import Motion, Result, Structure, metrics, run_simplified, sine_suite


def test_response_spectrum_sorted_and_equal_to_single_runs():
    s = Structure(T_eq=0.5, w_s=120.0)
    motions = sine_suite(periods=[1.0, 0.3, 0.5], amplitudes_gal=(200.0,))
    sp = metrics.response_spectrum(s, motions)
    np.testing.assert_allclose(sp.periods, [0.3, 0.5, 1.0])
    for p, peak in zip(sp.periods, sp.max_disp_m, strict=True):
        assert peak == run_simplified(s, Motion.sine(p, 200.0)).max_disp_m
    np.testing.assert_allclose(sp.max_disp_mm, sp.max_disp_m * 1e3)
    assert sp.status == ("ok", "ok", "ok")
    # resonance: the input period equal to T_eq gives the largest peak of the three
    assert int(np.argmax(sp.max_disp_m)) == 1


def test_response_spectrum_custom_run_and_kwargs():
    seen = []

    def fake(structure, motion, scale=1.0):
        seen.append(motion.meta["period"])
        return Result(scale * motion.meta["period"], 0.0, 0.0, "diverged", 1, 0.01)

    s = Structure(T_eq=1.0, w_s=100.0)
    sp = metrics.response_spectrum(
        s, sine_suite(periods=[2.0, 1.0], amplitudes_gal=(50,)), run=fake, scale=3.0
    )
    assert seen == [2.0, 1.0]
    np.testing.assert_allclose(sp.max_disp_m, [3.0, 6.0])
    assert sp.status == ("diverged", "diverged")


def test_response_spectrum_bad_input():
    s = Structure(T_eq=1.0, w_s=100.0)
    with pytest.raises(ValueError, match="^motions: empty"):
        metrics.response_spectrum(s, [])
    with pytest.raises(ValueError, match=r"^motions: .*no meta\['period'\]"):
        metrics.response_spectrum(s, [Motion.from_array([0.0, 1.0], 0.01, name="rec")])


def test_correlation():
    rng = np.random.default_rng(3)
    a = rng.random(20)
    b = 0.3 * a + 0.2 * rng.random(20)
    assert metrics.correlation(a, b) == pytest.approx(np.corrcoef(a, b)[0, 1], rel=1e-12)
    assert metrics.correlation(a, 2 * a + 1) == pytest.approx(1.0)
    assert metrics.correlation(a, -a) == pytest.approx(-1.0)
    assert math.isnan(metrics.correlation(a, np.ones(20)))
    with pytest.raises(ValueError, match="lengths differ"):
        metrics.correlation(a, a[:-1])
    with pytest.raises(ValueError, match="at least 2"):
        metrics.correlation([1.0], [1.0])
    with pytest.raises(ValueError, match="finite"):
        metrics.correlation([1.0, np.nan], [1.0, 2.0])


def test_ratio():
    np.testing.assert_allclose(metrics.ratio([2.0, 3.0], [1.0, 6.0]), [2.0, 0.5])
    r = metrics.ratio([1.0, 1.0], [0.0, 2.0])
    assert math.isnan(r[0]) and r[1] == 0.5
    assert metrics.ratio(3.0, 1.5) == 2.0
    assert isinstance(metrics.ratio(3.0, 1.5), float)
    assert math.isnan(metrics.ratio(1.0, 0.0))
