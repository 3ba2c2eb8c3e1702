"""Verification of the detailed model: the code does what the equations of docs/architecture.md
§4.3 say.

The reference linear system is built here independently of :mod:`solver.detailed`: bodies
as rigid bodies in global coordinates, every spring/damper as a pair of attachment points and
a direction, point kinematics from full rotation matrices differentiated numerically, the
linear creep forces written out from the creepage definitions.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from solver import Motion, Structure
from solver import detailed as d
from solver.units import G
from solver.vehicle import Vehicle

V0 = Vehicle.shinkansen()


# --------------------------------------------------------------------- independent builder
def _rot(phi, theta, psi):
    cx, sx = np.cos(phi), np.sin(phi)
    cy, sy = np.cos(theta), np.sin(theta)
    cz, sz = np.cos(psi), np.sin(psi)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


class Ref:
    """Bodies: name -> (CG position, DOF indices for y, z, roll, pitch, yaw; None = absent)."""

    def __init__(self, v: Vehicle, structure: Structure | None):
        self.v = v
        a, b = v.bogie_half_distance, v.wheelbase_half
        self.bodies = {"car": (np.array([0.0, 0.0, v.carbody_cg_height]), [0, 1, 2, 3, 4])}
        masses = [(v.carbody_weight / G, (v.carbody_Ix, v.carbody_Iy, v.carbody_Iz), 0)]
        for j, xt in enumerate((a, -a)):
            i0 = 5 + 5 * j
            self.bodies[f"t{j}"] = (np.array([xt, 0.0, v.truck_cg_height]), list(range(i0, i0 + 5)))
            masses.append((v.truck_weight / G, (v.truck_Ix, v.truck_Iy, v.truck_Iz), i0))
            for m, xw in enumerate((xt + b, xt - b)):
                k = 2 * j + m
                w0 = 15 + 4 * k
                self.bodies[f"w{k}"] = (
                    np.array([xw, 0.0, v.wheel_radius]),
                    [w0, w0 + 1, w0 + 2, None, w0 + 3],
                )
        self.n = 32
        self.M = np.zeros((32, 32))
        for mass, (ix, iy, iz), i0 in masses:
            self.M[i0, i0] = self.M[i0 + 1, i0 + 1] = mass
            self.M[i0 + 2, i0 + 2], self.M[i0 + 3, i0 + 3], self.M[i0 + 4, i0 + 4] = ix, iy, iz
        for k in range(4):
            w0 = 15 + 4 * k
            mw = v.wheelset_weight / G
            self.M[w0, w0] = self.M[w0 + 1, w0 + 1] = mw
            self.M[w0 + 2, w0 + 2] = v.wheelset_Ix
            self.M[w0 + 3, w0 + 3] = v.wheelset_Iz
        self.lat = np.zeros(32)
        for i in (0, 5, 10, 15, 19, 23, 27):
            self.lat[i] = self.M[i, i]
        self.M[31, 31] = structure.M_s if structure else 1.0
        self.lat[31] = structure.M_s if structure else 0.0
        self.K = np.zeros((32, 32))
        self.C = np.zeros((32, 32))
        self.K[31, 31] = structure.K1 if structure else 1e12
        self.C[31, 31] = structure.c if structure else 0.0

    def point(self, body, X, q):
        """Global displacement of the material point at global position X of ``body``."""
        if body == "rail":
            return np.array([0.0, q[31], 0.0])
        cg, idx = self.bodies[body]
        vals = [q[i] if i is not None else 0.0 for i in idx]
        r = X - cg
        return np.array([0.0, vals[0], vals[1]]) + _rot(vals[2], vals[3], vals[4]) @ r - r

    def jac(self, body, X, n):
        """Row: d (displacement . n) / dq, central differences."""
        h = 1e-7
        row = np.zeros(32)
        for i in range(32):
            qp = np.zeros(32)
            qp[i] = h
            row[i] = (self.point(body, X, qp) - self.point(body, X, -qp)) @ n / (2 * h)
        return row

    def link(self, A, B, X, n, k=0.0, c=0.0):
        j = self.jac(A, X, n) - self.jac(B, X, n)
        self.K += k * np.outer(j, j)
        self.C += c * np.outer(j, j)
        return j

    def build(self, linear_lateral: float | None = None):
        v = self.v
        ex, ey, ez = np.eye(3)
        a, b = v.bogie_half_distance, v.wheelbase_half
        for j, xt in enumerate((a, -a)):
            for sg in (1, -1):
                X = np.array([xt, sg * v.air_spring_half_spacing, v.air_spring_height])
                self.link("car", f"t{j}", X, ez, v.air_spring_kz, v.air_spring_cz)
                self.link("car", f"t{j}", X, ey, v.air_spring_ky)
                self.link("car", f"t{j}", X, ex, v.air_spring_kx)
                Xy = np.array([xt, sg * v.yaw_damper_half_spacing, v.air_spring_height])
                self.link("car", f"t{j}", Xy, ex, c=v.yaw_damper_c)
            self.link(
                "car", f"t{j}", np.array([xt, 0, v.lateral_damper_height]), ey, c=v.lateral_damper_c
            )
            for m, xw in enumerate((xt + b, xt - b)):
                k = 2 * j + m
                for sg in (1, -1):
                    X = np.array([xw, sg * v.axle_box_half_spacing, v.wheel_radius])
                    self.link(f"t{j}", f"w{k}", X, ez, v.axle_spring_kz, v.axle_damper_cz)
                    self.link(f"t{j}", f"w{k}", X, ey, v.axle_box_ky)
                    self.link(f"t{j}", f"w{k}", X, ex, v.axle_box_kx)
                self._wheelset_contact(k, xw, linear_lateral)

    def _wheelset_contact(self, k, xw, linear_lateral):
        v = self.v
        ex, ey, ez = np.eye(3)
        Q0 = v.total_weight / 8
        delta0 = v.hertz_G * Q0 ** (2 / 3)
        kh = 1.5 * Q0 / delta0  # dQ/d(delta) of (delta/G)^1.5 at Q0
        w = f"w{k}"
        ipsi = 15 + 4 * k + 3
        lam, r0, b0, V = v.conicity, v.wheel_radius, v.contact_half_distance, v.speed
        if linear_lateral is not None:
            self.link(w, "rail", np.array([xw, 0.0, 0.0]), ey, linear_lateral)
        for sg in (1, -1):
            X = np.array([xw, sg * b0, 0.0])  # contact point at rail level
            self.link(w, "rail", X, ez, kh)
            jy = self.jac(w, X, ey) - self.jac("rail", X, ey)
            jx = self.jac(w, X, ex)
            epsi = np.zeros(32)
            epsi[ipsi] = 1.0
            # F_y = -f22 (ydot/V - psi); F_x = -f11 xi_x, xi_x = -s (lam y / r0 + b0 psidot / V)
            dFy_dq, dFy_dv = v.kalker_f22 * epsi, -v.kalker_f22 / V * jy
            dFx_dq = v.kalker_f11 * sg * lam / r0 * jy
            dFx_dv = v.kalker_f11 * sg * b0 / V * epsi
            # generalised force J^T F moves to the left-hand side with a minus sign
            self.K -= np.outer(jy, dFy_dq) + np.outer(jx, dFx_dq)
            self.C -= np.outer(jy, dFy_dv) + np.outer(jx, dFx_dv)


def _ref(v=V0, structure=None, linear_lateral=None):
    r = Ref(v, structure)
    r.build(linear_lateral)
    return r


def _eig(M, C, K):
    n = M.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    return scipy.linalg.eigvals(A)


# ----------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("h_cg", [1.25, 1.40, 1.45])
def test_static_equilibrium_wheel_loads(h_cg):
    v = V0.replace(carbody_cg_height=h_cg)
    model = d.assemble(v, Structure(T_eq=0.5, w_s=18))
    q, e, aux = d.static_equilibrium(model)
    Q = aux[:8]
    assert np.allclose(Q, 55.75e3, rtol=1e-3)
    assert Q.sum() == pytest.approx(v.total_weight, rel=1e-9)
    # the air springs carry the carbody: static deflection W_c / (4 kz)
    sag = v.carbody_weight / (4 * v.air_spring_kz)
    assert -(e[19:23] - e[19:23].mean()).max() < 1e-9
    assert -e[19] == pytest.approx(sag, rel=1e-6)


def test_linearised_matrices_match_independent_build():
    st = Structure(T_eq=1.0, w_s=100.0)
    M, C, K = d.linearized_matrices(V0, st)
    ref = _ref(V0, st)
    assert np.allclose(M, ref.M, rtol=1e-12, atol=0)
    assert np.allclose(K, ref.K, rtol=1e-6, atol=1e-3 * np.abs(K).max() * 1e-6)
    assert np.allclose(C, ref.C, rtol=1e-6, atol=1e-9 * np.abs(C).max())


def test_eigenfrequencies_against_independent_scipy_solve():
    st = Structure(T_eq=1.0, w_s=100.0)
    f_solver, z_solver = d.modes(V0, st)
    lam = _eig(*(lambda r: (r.M, r.C, r.K))(_ref(V0, st)))
    lam = lam[lam.imag > 1e-9]
    wn = np.sort(np.abs(lam))
    assert f_solver.size == wn.size
    assert np.allclose(f_solver, wn / (2 * np.pi), rtol=1e-6)
    # all modes are stable at 260 km/h (no hunting)
    assert _eig(*(lambda r: (r.M, r.C, r.K))(_ref(V0, st))).real.max() < 1e-6
    # the two rolling modes of docs/architecture.md §4.6: lower centre ~0.61 Hz, upper ~0.81 Hz
    fv, zv = d.modes(V0)
    low = fv[(fv > 0.5) & (fv < 0.75)]
    up = fv[(fv > 0.75) & (fv < 0.95)]
    assert low.size >= 1 and up.size >= 1
    assert np.all(zv[fv < 1.0] > 0.1)  # heavily damped by creep and the dampers


def _exact_linear(ref, ag, dt):
    """Exact response x' = A x + b ag(t) for ag piecewise linear at steps dt (from rest)."""
    n = ref.n
    A = np.block(
        [
            [np.zeros((n, n)), np.eye(n)],
            [-np.linalg.solve(ref.M, ref.K), -np.linalg.solve(ref.M, ref.C)],
        ]
    )
    bvec = np.concatenate([np.zeros(n), -np.linalg.solve(ref.M, ref.lat)])
    N = 2 * n
    aug = np.zeros((N + 2, N + 2))
    aug[:N, :N] = A * dt
    aug[:N, N] = bvec * dt
    aug[N, N + 1] = 1.0
    E = scipy.linalg.expm(aug)
    Phi, F1, F2 = E[:N, :N], E[:N, N], E[:N, N + 1]
    x = np.zeros(N)
    out = np.zeros((ag.size, n))
    for i in range(1, ag.size):
        x = Phi @ x + F1 * ag[i - 1] + F2 * (ag[i] - ag[i - 1])
        out[i] = x[:n]
    return out


def test_linear_contacts_time_history_against_exact_integration():
    st = Structure(T_eq=0.8, w_s=50.0, hysteresis="linear")
    klat = 2e7
    motion = Motion.sine(0.7, 40.0, cycles=3, free_vibration=1.0, dt=1e-3)
    model = d.assemble(V0, st, linear_contact=klat)
    prep = d.prepare(model, 1e-3)
    res = d.simulate(prep, motion.resampled(1e-3), record=True)
    assert res.status == "ok"
    ref = _ref(V0, st, linear_lateral=klat)
    x = _exact_linear(ref, motion.resampled(1e-3), 1e-3)
    h = res.history
    for name, exact in (
        ("disp", x[:, 31]),
        ("rel_disp_carbody", x[:, 0] - x[:, 31]),
        ("rel_disp_wheelset", x[:, 15] - x[:, 31]),
    ):
        err = np.max(np.abs(h[name] - exact)) / np.max(np.abs(exact))
        assert err < 0.01, (name, err)
    assert np.max(np.abs(exact)) > 1e-4


@pytest.fixture(scope="module")
def light_deck_1000():
    st = Structure(T_eq=0.5, w_s=18.0)
    return d.run_detailed(st, Motion.sine(0.5, 1000.0), record=True)


def test_creep_never_exceeds_mu_q(light_deck_1000):
    r = light_deck_1000
    # the kernel tracks max creep/(mu Q) over every wheel and step
    assert r.max_creep_utilisation <= 1.0 + 1e-9
    assert r.max_creep_utilisation > 0.99  # saturation is actually reached in this case
    h = r.history
    q = np.vstack([h["wheel_load_ratio_0"], h["wheel_load_ratio_1"]]) * V0.static_wheel_load
    assert np.all(np.abs(h["creep_force_lateral"]) <= V0.friction_coefficient * q.sum(0) + 1e-6)


@pytest.mark.parametrize(
    "T_in, acc", [(1.3, 200.0), (0.5, 1000.0)], ids=["200gal-1.3s", "1000gal-0.5s"]
)
def test_energy_balance(T_in, acc):
    r = d.run_detailed(Structure(T_eq=0.5, w_s=18.0), Motion.sine(T_in, acc))
    assert r.energy["input"] > 0
    assert r.energy["error"] < 1e-3, r.energy
    assert r.energy["damping"] > 0 and r.energy["contact"] > 0


def test_energy_balance_is_not_trivial_with_linear_contacts():
    st = Structure(T_eq=1.0, w_s=35.0, hysteresis="linear")
    model = d.assemble(V0, st, linear_contact=2e7)
    r = d.simulate(d.prepare(model, 1e-3), Motion.sine(1.0, 50.0, cycles=3).resampled(1e-3))
    assert r.energy["error"] < 1e-6
    assert r.energy["input"] > 0


@pytest.mark.parametrize(
    "T_in, acc", [(0.5, 200.0), (1.3, 200.0)], ids=["200gal-0.5s", "200gal-1.3s"]
)
def test_dt_convergence(T_in, acc):
    st = Structure(T_eq=0.5, w_s=18.0)
    m = Motion.sine(T_in, acc)
    r1 = d.run_detailed(st, m)
    r2 = d.run_detailed(st, m, dt=r1.dt / 2)
    assert r1.dt == d.DEFAULT_DT
    assert abs(r1.max_disp_m / r2.max_disp_m - 1) < 0.01
    assert r2.max_flange_force_N > 1e3
    assert abs(r1.max_flange_force_N / r2.max_flange_force_N - 1) < 0.01


def test_run_detailed_outcomes_and_result_fields(light_deck_1000):
    r = light_deck_1000
    assert r.status in ("wheel_unloaded", "derailed")
    assert r.min_wheel_load_ratio <= 0.0
    assert 0 <= r.min_wheel_load_wheel < 8
    assert r.unloaded_time_s > 0
    s = r.summary()
    for key in (
        "max_rel_disp_carbody_m",
        "max_flange_force_N",
        "max_creep_force_N",
        "min_wheel_load_ratio",
        "min_wheel_load_wheel",
        "unloaded_time_s",
        "energy_error",
    ):
        assert key in s
    assert len(r.history["t"]) == r.n_steps + 1


def test_keep_on_track_never_lifts_and_small_input_is_ok():
    st = Structure(T_eq=1.0, w_s=100.0)
    r = d.run_detailed(st, Motion.sine(1.0, 50.0, cycles=3), keep_on_track=True)
    assert r.status == "ok" and r.keep_on_track
    assert 0.5 < r.min_wheel_load_ratio < 1.0
    assert r.max_creep_utilisation < 1.0


def test_overturning_is_flagged_derailed():
    # a slow ramp of ground acceleration beyond the overturning coefficient (~0.65 g)
    dt = 0.01
    t = np.arange(0, 30, dt)
    ag = np.minimum(t / 20.0, 1.0) * 1.0 * G
    r = d.run_detailed(Structure(T_eq=0.5, w_s=300), Motion.from_array(ag, dt, unit="m/s2"))
    assert r.status == "derailed"
    assert r.n_steps < (t.size - 1) * 10


def test_bad_input():
    st = Structure(T_eq=0.5, w_s=18.0)
    m = Motion.sine(0.5, 50.0, cycles=2)
    with pytest.raises(ValueError, match="dt"):
        d.run_detailed(st, m, dt=0.0)
    with pytest.raises(ValueError, match="vehicle"):
        d.run_detailed(st, m, vehicle="shinkansen")
    with pytest.raises(ValueError, match="structure"):
        d.run_detailed(None, m)


def test_newton_failure_is_reported_as_diverged_not_raised():
    st = Structure(T_eq=0.5, w_s=18.0)
    prep = d.prepare(d.assemble(V0, st), 1e-3)
    r = d.simulate(prep, Motion.sine(0.5, 1000.0).resampled(1e-3), max_iter=1)
    assert r.status == "diverged"
    assert r.n_steps < 100
