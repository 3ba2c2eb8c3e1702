"""Verification of the simplified model (rigid train mass on the structure SDOF).

Closed-form harmonic steady state, Chopra's El Centro spectral values, the model's mass and
period, the default step's convergence, and the bookkeeping of ``run_simplified``.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from solver import Motion, Structure, run_simplified
from solver.simplified import default_dt
from solver.units import G

INCH = 0.0254
CHOPRA_D_IN = {0.5: 2.67, 1.0: 5.97, 2.0: 7.46}


def _steady_amplitude(structure: Structure, ratio: float, a0: float) -> tuple[float, float]:
    """(measured, closed-form) steady-state |u| (m) under ag = a0 sin(r w t), a0 in m/s^2."""
    w = structure.omega
    zeta = structure.damping
    forcing_period = structure.T_eq / ratio
    # long enough for the free transient to decay: exp(-zeta w t) < 1e-7 at the window start
    t_decay = 16.0 / (zeta * w)
    n_cycles = int(np.ceil(t_decay / forcing_period)) + 10
    dt = min(structure.T_eq, forcing_period) / 200.0
    t = np.arange(int(round(n_cycles * forcing_period / dt)) + 1) * dt
    acc = a0 * np.sin(2 * np.pi * t / forcing_period)
    res = run_simplified(structure, Motion.from_array(acc, dt, unit="m/s2"), dt=dt, record=True)
    assert res.status == "ok"
    window = res.history["t"] >= t[-1] - 5 * forcing_period
    measured = float(np.max(np.abs(res.history["disp"][window])))
    closed = a0 / w**2 / np.sqrt((1 - ratio**2) ** 2 + (2 * zeta * ratio) ** 2)
    return measured, closed


@pytest.mark.parametrize("ratio", [0.5, 1.0, 2.0])
def test_linear_harmonic_steady_state(ratio):
    s = Structure(T_eq=0.8, w_s=150.0, hysteresis="linear", damping=0.05)
    measured, closed = _steady_amplitude(s, ratio, a0=2.0)
    assert measured == pytest.approx(closed, rel=0.005)


@pytest.fixture(scope="module")
def elcentro(test_data):
    data = np.loadtxt(test_data / "elcentro_chopra.csv", delimiter=",", skiprows=1)
    return Motion.from_array(data[:, 1], 0.02, unit="g", name="El Centro")


@pytest.mark.parametrize("T", sorted(CHOPRA_D_IN))
def test_elcentro_chopra_newmark(elcentro, T):
    s = Structure(T_eq=T, w_s=120.0, hysteresis="linear", damping=0.02)
    res = run_simplified(s, elcentro)
    assert res.status == "ok"
    assert res.max_disp_m / INCH == pytest.approx(CHOPRA_D_IN[T], rel=0.01)


def test_mass_is_structure_plus_train():
    s = Structure(T_eq=0.6, w_s=180.0, hysteresis="linear", damping=0.05, train_weight_kN=446.0)
    assert s.M_s == pytest.approx(180.0 * 25.0 * 1e3 / G)
    assert s.M_t == pytest.approx(446e3 / G)
    assert s.M == pytest.approx(s.M_s + s.M_t)
    # the mass the kernel integrates: from the recorded equation of motion
    # M * acc_abs + c * v + f = 0, least squares over the whole run
    res = run_simplified(s, Motion.sine(0.5, 300.0), record=True)
    h = res.history
    acc = h["acc_abs"]
    m_fit = -float(np.dot(acc, s.c * h["vel"] + h["force"]) / np.dot(acc, acc))
    assert m_fit == pytest.approx(s.M_s + s.M_t, rel=1e-6)
    assert res.energy["kinetic"] == pytest.approx(0.5 * s.M * h["vel"][-1] ** 2, rel=1e-9)
    # an empty car changes the mass (so the train is really in it)
    light = Structure(T_eq=0.6, w_s=180.0, hysteresis="linear", train_weight_kN=0.0)
    assert light.M == pytest.approx(s.M_s)


def _free_period(h: dict[str, np.ndarray], t0: float) -> float:
    """Mean period (s) between upward zero crossings of disp after t0 (linear interpolation)."""
    t, u = h["t"], h["disp"]
    sel = t >= t0
    t, u = t[sel], u[sel]
    i = np.flatnonzero((u[:-1] < 0) & (u[1:] >= 0))
    tc = t[i] - u[i] * (t[i + 1] - t[i]) / (u[i + 1] - u[i])
    assert tc.size >= 5
    return float((tc[-1] - tc[0]) / (tc.size - 1))


@pytest.mark.parametrize("T", [0.25, 1.0, 3.0])
def test_linear_period_is_T_eq(T):
    """Free vibration after a short pulse, undamped: the period is T_eq.

    Newmark's average-acceleration rule lengthens the period to pi dt / arctan(pi dt / T)
    (3.3e-4 relative at dt = T/100); the measured period must match that to 1e-5 and T_eq
    to 5e-4.
    """
    s = Structure(T_eq=T, w_s=90.0, hysteresis="linear", damping=0.0)
    dt = T / 100
    n_pulse = 5
    acc = np.zeros(n_pulse + int(12 * T / dt))
    acc[1:n_pulse] = 1.0
    res = run_simplified(s, Motion.from_array(acc, dt, unit="m/s2"), dt=dt, record=True)
    measured = _free_period(res.history, 2 * n_pulse * dt)
    assert measured == pytest.approx(np.pi * dt / np.arctan(np.pi * dt / T), rel=1e-5)
    assert measured == pytest.approx(T, rel=5e-4)
    # and K1 is (M_s + M_t)(2 pi / T_eq)^2
    assert s.K1 == pytest.approx((s.M_s + s.M_t) * (2 * np.pi / T) ** 2)


CONVERGENCE_CASES = list(
    itertools.product(
        [0.3, 1.0, 2.0],  # T_eq, s
        ["standard", "bilinear"],
        [(0.4, 1000.0), (1.0, 200.0), (2.5, 1000.0)],  # input sine (period s, amplitude gal)
    )
)


def test_default_dt_converged():
    """Halving the default step changes the peak displacement by < 1 % (yielding cases too)."""
    n_yield = 0
    worst = 0.0
    for T, hyst, (Tin, amp) in CONVERGENCE_CASES:
        s = Structure(T_eq=T, w_s=150.0, hysteresis=hyst)
        m = Motion.sine(Tin, amp)
        dt = default_dt(s, m)
        assert dt <= min(m.dt, T / 100.0, 0.005)
        r1 = run_simplified(s, m)
        r2 = run_simplified(s, m, dt=dt / 2)
        assert r1.dt == dt and r1.status == "ok" and r2.status == "ok"
        n_yield += r1.max_disp_m > s.d_y
        worst = max(worst, abs(r1.max_disp_m / r2.max_disp_m - 1))
    assert worst < 0.01
    assert n_yield >= len(CONVERGENCE_CASES) // 2


def test_record_history_and_peaks():
    s = Structure(T_eq=0.5, w_s=100.0, hysteresis="standard")
    m = Motion.sine(0.5, 1000.0)
    res = run_simplified(s, m, record=True)
    h = res.history
    assert set(h) == {"t", "disp", "vel", "acc_abs", "force"}
    assert h["t"].size == res.n_steps + 1
    assert h["t"][1] == pytest.approx(res.dt)
    assert res.max_disp_m == pytest.approx(np.max(np.abs(h["disp"])))
    assert res.residual_disp_m == pytest.approx(h["disp"][-1])
    assert res.max_abs_acc_m_s2 == pytest.approx(np.max(np.abs(h["acc_abs"])))
    assert res.max_force_N == pytest.approx(np.max(np.abs(h["force"])))
    assert res.max_disp_m > 2 * s.d_y  # this case yields
    # the same run without recording gives the same peaks
    res2 = run_simplified(s, m)
    assert res2.history is None
    assert res2.max_disp_m == res.max_disp_m
    # velocity is the derivative of displacement (trapezoidal rule of Newmark gamma = 1/2)
    du = np.diff(h["disp"])
    np.testing.assert_allclose(du, 0.5 * res.dt * (h["vel"][1:] + h["vel"][:-1]), atol=1e-12)


def test_zero_motion_stays_at_rest():
    s = Structure(T_eq=1.0, w_s=100.0)
    res = run_simplified(s, Motion.from_array(np.zeros(100), 0.01))
    assert res.status == "ok" and res.max_disp_m == 0.0 and res.max_force_N == 0.0


def test_newton_failure_reported_as_diverged(monkeypatch):
    """A step whose Newton iterations do not converge stops the run with status "diverged";
    the peaks and the history are those reached until then."""
    import solver.simplified as simplified

    s = Structure(T_eq=0.5, w_s=100.0, hysteresis="standard")
    m = Motion.sine(0.5, 1000.0)
    full = run_simplified(s, m)
    assert full.status == "ok" and full.converged
    monkeypatch.setattr(simplified, "MAX_ITER", 1)  # one evaluation: fails once it yields
    res = run_simplified(s, m, record=True)
    assert res.status == "diverged" and not res.converged
    assert 0 < res.n_steps < full.n_steps
    assert res.history["t"].size == res.n_steps + 1
    assert res.max_disp_m <= full.max_disp_m * (1 + 1e-9)
    # up to the failing step the run is the converged one
    assert res.max_disp_m == pytest.approx(np.max(np.abs(res.history["disp"])))


def test_newton_iteration_count():
    """Linear runs need exactly one force evaluation per step (the first update is exact);
    yielding runs need more, but few."""
    s = Structure(T_eq=0.5, w_s=100.0, hysteresis="linear")
    m = Motion.sine(0.5, 200.0)
    res = run_simplified(s, m)
    assert res.newton_iterations == res.n_steps
    s = Structure(T_eq=0.5, w_s=100.0, hysteresis="standard")
    res = run_simplified(s, Motion.sine(0.5, 1000.0))
    assert res.n_steps < res.newton_iterations < 1.5 * res.n_steps
