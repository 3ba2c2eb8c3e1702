"""Detailed train model (DESIGN.md §4.3-4.5): one 31-DOF car on the structure SDOF.

DOFs (32, SI, lateral ones relative to the ground, vertical ones absolute, small rotations):
carbody ``0-4`` (y, z, roll, pitch, yaw); truck j ``5 + 5j + (0-4)`` (same; j = 0 front at
x = +a); wheelset k ``15 + 4k + (y, z, roll, yaw)`` (k = 2j + m, x = x_truck + b for m = 0,
- b for m = 1); structure ``31`` (the rail's lateral position). Every lateral DOF carries
``-m ag``; gravity acts on the vertical DOFs.

Method. The linear part (lumped masses, springs and dampers) is assembled once. The nonlinear
forces are functions of NE = 23 *element coordinates* ``e = B^T q`` (:mod:`solver.contact`).
Newmark (beta = 1/4, gamma = 1/2) gives, in each step, ``K_eff q = b - B g`` with a constant
``K_eff = a0 M + a1 C + K + B diag(k_ref) B^T`` (``k_ref``: the linearised static contact
stiffness and creep damping, the structure's K1) and ``g = k_ref e - s(e)``. ``K_eff`` is
inverted once; the modified-Newton iteration then runs in the 23-dimensional element space:
``e = B^T K_eff^-1 b + R g``, ``R = B^T K_eff^-1 B`` (precomputed), until the change of ``g``
— exactly the unbalanced force ``B (g_new - g)`` — is below ``TOL (Q0 + |s|)`` for every
element. The full state is recovered once per step. Inertia dominates the effective stiffness
at the default step (a0 m_wheelset = 7e9 N/m against 1.1e9 N/m Hertz), so the fixed matrix
converges in about two iterations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from solver import contact as ct
from solver import hysteresis as hy
from solver.motion import Motion
from solver.result import DetailedResult
from solver.simplified import check_dt
from solver.structure import Structure
from solver.units import G as GRAVITY
from solver.vehicle import Vehicle

NDOF = 32
NE = ct.NE
S_DOF = 31
BETA = 0.25
GAMMA = 0.5
TOL = 1e-6  # element-wise: |g_new - g| <= TOL * (Q0 + |s|)
MAX_ITER = 50
FASTMATH = {"nsz", "arcp", "contract", "reassoc"}  # no nnan/ninf: inf and NaN checks stay valid
DEFAULT_DT = 1e-3

CARBODY = 0
E_LAT_ = ct.E_LAT
E_STRUCT_ = ct.E_STRUCT


def truck_dof(j: int) -> int:
    """First DOF of truck j (0 front, 1 rear)."""
    return 5 + 5 * j


def wheelset_dof(k: int) -> int:
    """First DOF of wheelset k (0-3, front to rear)."""
    return 15 + 4 * k


LAT_DOFS = (0, 5, 10, 15, 19, 23, 27, S_DOF)
VERT_DOFS = (1, 6, 11, 16, 20, 24, 28)

# status codes of the kernel
OK, UNLOADED, DERAILED, DIVERGED = 0, 1, 2, 3
STATUS_NAMES = {OK: "ok", UNLOADED: "wheel_unloaded", DERAILED: "derailed", DIVERGED: "diverged"}

#: history rows written by the kernel when recording
HIST_NAMES = (
    "t",
    "disp",
    "vel",
    "acc_abs",
    "force",
    "rel_disp_carbody",
    "rel_disp_truck",
    "rel_disp_wheelset",
    "acc_carbody_abs",
    "acc_truck_abs",
    "acc_wheelset_abs",
    "flange_force",
    "creep_force_lateral",
    "rail_lateral_force",
    "min_wheel_load_ratio",
    "lateral_stopper_force",
    "vertical_stopper_force",
) + tuple(f"wheel_load_ratio_{i}" for i in range(8))
NHIST = len(HIST_NAMES)

# scalar outputs of the kernel
(
    O_STATUS,
    O_STEPS,
    O_UMAX,
    O_URES,
    O_AMAX,
    O_FMAX,
    O_ITERS,
    O_RC,
    O_RT,
    O_RW,
    O_AC,
    O_FLANGE,
    O_CREEP,
    O_QMIN,
    O_QMIN_T,
    O_QMIN_I,
    O_UNLOAD_T,
    O_E_IN,
    O_E_DAMP,
    O_E_HYST,
    O_E_CONTACT,
    O_CREEP_UTIL,
    O_MAXIT,
    O_ELAT,
) = range(24)
NOUT = 24


# ---------------------------------------------------------------------------------- assembly
def _point_row(dof0: int, n_rot: int, r: tuple[float, float, float], axis: int) -> dict:
    """Coefficients of a body point's displacement along ``axis`` (0 x, 1 y, 2 z).

    The body has DOFs (y, z, roll, pitch, yaw) from ``dof0`` (``n_rot == 3``) or
    (y, z, roll, yaw) (a wheelset, ``n_rot == 2``, no pitch). ``r``: point offset from the
    centre of gravity, m. Small rotations: d = u + omega x r.
    """
    rx, ry, rz = r
    y, z, phi = dof0, dof0 + 1, dof0 + 2
    theta = dof0 + 3 if n_rot == 3 else None
    psi = dof0 + 4 if n_rot == 3 else dof0 + 3
    row: dict[int, float] = {}

    def add(i, c):
        if i is not None and c != 0.0:
            row[i] = row.get(i, 0.0) + c

    if axis == 0:
        add(theta, rz)
        add(psi, -ry)
    elif axis == 1:
        add(y, 1.0)
        add(psi, rx)
        add(phi, -rz)
    else:
        add(z, 1.0)
        add(phi, ry)
        add(theta, -rx)
    return row


def _rel(a: dict, b: dict) -> np.ndarray:
    v = np.zeros(NDOF)
    for i, c in a.items():
        v[i] += c
    for i, c in b.items():
        v[i] -= c
    return v


@dataclass
class Model:
    """The assembled detailed model (arrays in SI). Built by :func:`assemble`."""

    vehicle: Vehicle
    structure: Structure | None
    mass: np.ndarray  # (32,) lumped masses / inertias, kg / kg m^2
    K: np.ndarray  # (32, 32) linear springs, N/m
    C: np.ndarray  # (32, 32) linear dampers, N s/m
    lat: np.ndarray  # (32,) masses carrying -m ag, kg
    fgrav: np.ndarray  # (32,) gravity loads, N
    B: np.ndarray  # (32, NE) element coordinate vectors
    dampers: np.ndarray  # (nd, NDOF) damper vectors (sparse use in the kernel)
    damper_c: np.ndarray  # (nd,) N s/m
    par: np.ndarray  # contact parameters (layout solver.contact.C_*)
    P_hy: np.ndarray  # structure hysteresis parameters
    Q0: float  # static wheel load, N
    keep_on_track: bool
    linear_contact: bool


def assemble(
    vehicle: Vehicle,
    structure: Structure | None = None,
    keep_on_track: bool = False,
    linear_contact: float | None = None,
) -> Model:
    """Assemble masses, linear springs/dampers, element vectors and contact parameters.

    ``structure=None`` fixes the rail (the structure DOF gets a unit mass and a very stiff
    linear spring; used by the eigen-analysis). ``linear_contact`` (N/m, verification only):
    replace the contacts by linear springs (Hertz by its static tangent, plus this lateral
    wheel-rail stiffness), keep creep linear, switch off flange contact and stoppers.
    """
    v = vehicle
    mc, mt, mw = v.carbody_mass, v.truck_mass, v.wheelset_mass
    a, b = v.bogie_half_distance, v.wheelbase_half
    r0, b0 = v.wheel_radius, v.contact_half_distance
    hc, ha, ht = v.carbody_cg_height, v.air_spring_height, v.truck_cg_height
    mass = np.zeros(NDOF)
    mass[0:5] = (mc, mc, v.carbody_Ix, v.carbody_Iy, v.carbody_Iz)
    for j in range(2):
        mass[truck_dof(j) : truck_dof(j) + 5] = (mt, mt, v.truck_Ix, v.truck_Iy, v.truck_Iz)
    for k in range(4):
        mass[wheelset_dof(k) : wheelset_dof(k) + 4] = (mw, mw, v.wheelset_Ix, v.wheelset_Iz)
    K = np.zeros((NDOF, NDOF))
    C = np.zeros((NDOF, NDOF))
    dampers: list[np.ndarray] = []
    damper_c: list[float] = []

    springs: list[np.ndarray] = []
    spring_k: list[float] = []

    def spring(vec, k=0.0, c=0.0):
        if k:
            springs.append(vec)
            spring_k.append(k)
        if c:
            dampers.append(vec)
            damper_c.append(c)

    B = np.zeros((NDOF, NE))
    xt = (a, -a)
    for j in range(2):
        t0 = truck_dof(j)
        for side, sg in enumerate((1.0, -1.0)):
            ry = sg * v.air_spring_half_spacing
            pc = (xt[j], ry, ha - hc)
            pt = (0.0, ry, ha - ht)
            vz = _rel(_point_row(0, 3, pc, 2), _point_row(t0, 3, pt, 2))
            spring(vz, v.air_spring_kz, v.air_spring_cz)
            spring(_rel(_point_row(0, 3, pc, 1), _point_row(t0, 3, pt, 1)), v.air_spring_ky)
            spring(_rel(_point_row(0, 3, pc, 0), _point_row(t0, 3, pt, 0)), v.air_spring_kx)
            B[:, ct.E_VSTOP + 2 * j + side] = vz
        if v.yaw_damper_c > 0.0:
            for sg in (1.0, -1.0):
                ry = sg * v.yaw_damper_half_spacing
                pc = (xt[j], ry, ha - hc)
                pt = (0.0, ry, ha - ht)
                spring(
                    _rel(_point_row(0, 3, pc, 0), _point_row(t0, 3, pt, 0)),
                    c=v.yaw_damper_c,
                )
        hd = v.lateral_damper_height
        spring(
            _rel(
                _point_row(0, 3, (xt[j], 0.0, hd - hc), 1),
                _point_row(t0, 3, (0.0, 0.0, hd - ht), 1),
            ),
            c=v.lateral_damper_c,
        )
        hs = v.lateral_stopper_height
        B[:, ct.E_LSTOP + j] = _rel(
            _point_row(0, 3, (xt[j], 0.0, hs - hc), 1),
            _point_row(t0, 3, (0.0, 0.0, hs - ht), 1),
        )
        for m, xw in enumerate((b, -b)):
            k = 2 * j + m
            w0 = wheelset_dof(k)
            for sg in (1.0, -1.0):
                ry = sg * v.axle_box_half_spacing
                pt = (xw, ry, r0 - ht)
                pw = (0.0, ry, 0.0)
                spring(
                    _rel(_point_row(t0, 3, pt, 2), _point_row(w0, 2, pw, 2)),
                    v.axle_spring_kz,
                    v.axle_damper_cz,
                )
                spring(_rel(_point_row(t0, 3, pt, 1), _point_row(w0, 2, pw, 1)), v.axle_box_ky)
                spring(_rel(_point_row(t0, 3, pt, 0), _point_row(w0, 2, pw, 0)), v.axle_box_kx)
            # contact elements of wheelset k
            for side, sg in enumerate((1.0, -1.0)):
                B[:, ct.E_VERT + 2 * k + side] = _rel(_point_row(w0, 2, (0.0, sg * b0, -r0), 2), {})
            lat_vec = _rel(_point_row(w0, 2, (0.0, 0.0, -r0), 1), {S_DOF: 1.0})
            B[:, ct.E_LAT + k] = lat_vec
            B[w0 + 3, ct.E_YAW + k] = 1.0
    B[S_DOF, ct.E_STRUCT] = 1.0
    lat = np.zeros(NDOF)
    for i in LAT_DOFS:
        lat[i] = mass[i]
    fgrav = np.zeros(NDOF)
    for i in VERT_DOFS:
        fgrav[i] = -mass[i] * GRAVITY
    if structure is None:
        mass[S_DOF] = 1.0
        lat[S_DOF] = 0.0
        P_hy = hy.make_params("linear", 1e12, 1e12, 1e12)
        c_s = 0.0
    else:
        mass[S_DOF] = structure.M_s
        lat[S_DOF] = structure.M_s
        P_hy = structure.hysteresis_params()
        c_s = structure.c
    if c_s:
        vec = np.zeros(NDOF)
        vec[S_DOF] = 1.0
        spring(vec, c=c_s)
    Vk = np.array(springs)
    K[:, :] = Vk.T @ (np.array(spring_k)[:, None] * Vk)
    Vc = np.array(dampers)
    C[:, :] = Vc.T @ (np.array(damper_c)[:, None] * Vc)
    Q0 = v.static_wheel_load
    Gh = v.hertz_G
    d0 = Gh * Q0 ** (2.0 / 3.0)
    par = np.zeros(ct.NPAR)
    par[ct.C_Q0] = Q0
    par[ct.C_G] = Gh
    par[ct.C_D0] = d0
    par[ct.C_KH0] = 1.5 * Q0 / d0
    par[ct.C_MU] = v.friction_coefficient
    par[ct.C_F11] = v.kalker_f11
    par[ct.C_F22] = v.kalker_f22
    par[ct.C_V] = v.speed
    par[ct.C_R0] = r0
    par[ct.C_B0] = b0
    par[ct.C_LAMBDA] = v.conicity
    par[ct.C_GAP] = v.flange_gap
    par[ct.C_KR] = v.rail_tilt_k
    par[ct.C_TANA] = math.tan(math.radians(v.flange_angle_deg))
    par[ct.C_LS_GAP] = v.lateral_stopper_gap
    par[ct.C_LS_K] = v.lateral_stopper_k
    par[ct.C_VS_GAP] = v.vertical_stopper_gap
    par[ct.C_VS_K] = v.vertical_stopper_k
    par[ct.C_KEEP] = 1.0 if keep_on_track else 0.0
    if linear_contact is not None:
        par[ct.C_LINEAR] = 1.0
        par[ct.C_KLAT_LIN] = float(linear_contact)
        par[ct.C_LS_GAP] = 1e9
        par[ct.C_VS_GAP] = 1e9
    return Model(
        vehicle=v,
        structure=structure,
        mass=mass,
        K=K,
        C=C,
        lat=lat,
        fgrav=fgrav,
        B=B,
        dampers=np.array(dampers),
        damper_c=np.array(damper_c),
        par=par,
        P_hy=P_hy,
        Q0=Q0,
        keep_on_track=keep_on_track,
        linear_contact=linear_contact is not None,
    )


# ------------------------------------------------------------------------- static state
def _forces(model: Model, e: np.ndarray, ed: np.ndarray, eoff: np.ndarray):
    S = np.empty(hy.NSTATE)
    T = np.empty(hy.NSTATE)
    hy.init_state(model.P_hy, S)
    s = np.zeros(NE)
    aux = ct.empty_aux()
    ct.element_forces(e, ed, eoff, model.par, model.P_hy, S, T, s, aux)
    return s, aux


def static_equilibrium(model: Model, tol: float = 1e-10, max_iter: int = 50):
    """Static state under gravity (Newton on the full system, residual <= tol x car weight).

    Returns (q (32,) m/rad, e (NE,), aux): the DOFs, the element coordinates and the contact
    outputs (``aux[A_Q:A_Q+8]`` = wheel loads, N). Raises RuntimeError if it does not converge.
    """
    B = model.B
    kh0 = model.par[ct.C_KH0]
    Kt0 = model.K
    # statically the car may drift laterally on the rails (creep only acts on velocities):
    # the Newton matrix gets stiff lateral and yaw wheel-rail springs; gravity loads the
    # symmetric car with no lateral force, so they do not change the equilibrium
    kreg = np.zeros(NE)
    kreg[ct.E_LAT : ct.E_LAT + 4] = 1e8
    kreg[ct.E_YAW : ct.E_YAW + 4] = 1e8
    eoff = np.zeros(NE)
    zeros = np.zeros(NE)
    q = np.zeros(NDOF)
    for _ in range(max_iter):
        e = B.T @ q
        eoff[ct.E_LSTOP :] = e[ct.E_LSTOP :]  # stoppers are open at the static state
        s, aux = _forces(model, e, zeros, eoff)
        r = model.fgrav - model.K @ q - B @ s
        kt = np.zeros(NE)
        for i in range(8):
            d = -e[i]
            Q = aux[ct.A_Q + i]
            kt[i] = 1.5 * Q / d if (d > 0 and Q > 0 and not model.linear_contact) else kh0
        kt[ct.E_STRUCT] = model.P_hy[hy.P_K1]
        Kt = Kt0 + (B * (kt + kreg)) @ B.T
        if np.max(np.abs(r)) <= tol * model.vehicle.total_weight:
            break
        dq = np.linalg.solve(Kt, r)
        q = q + dq
    else:
        raise RuntimeError("static equilibrium of the vehicle did not converge")
    return q, e, aux


# ----------------------------------------------------------------------------- kernel
@njit(cache=True, fastmath=FASTMATH)
def detailed_kernel(
    ag,
    dt,
    mass,
    lat,
    fgrav,
    Kinv,
    WT,
    R,
    kref,
    b_idx,
    b_val,
    b_nnz,
    Cmat,
    par,
    eoff,
    P,
    q0,
    acc0,
    tol,
    max_iter,
    derail_limit,
    lift_limit,
    stop_on_unload,
    rec,
    hist,
    out,
    q_out,
    v_out,
):
    """Integrate the detailed model from the static state ``q0`` under ground acc ``ag``.

    ``ag`` m/s^2 at steps of ``dt`` s. ``Kinv = K_eff^-1`` (symmetric), ``WT = (Kinv B)^T``,
    ``R = B^T Kinv B`` (symmetric);
    ``b_*``: sparse element vectors (index, value, count per row); ``Cmat``: the (symmetric)
    linear damping matrix.
    ``acc0``: accelerations at t = 0 (relative). The final q and v go to ``q_out``, ``v_out``.
    Writes peaks and energies into ``out`` (layout ``O_*``) and, if ``rec``, the rows of
    :data:`HIST_NAMES` into ``hist``. Allocates its work arrays once, before the loop.
    """
    n = ag.size
    a0 = 1.0 / (BETA * dt * dt)
    a1 = GAMMA / (BETA * dt)
    a2 = 1.0 / (BETA * dt)
    Q0 = par[ct.C_Q0]
    S = np.empty(hy.NSTATE)
    T = np.empty(hy.NSTATE)
    hy.init_state(P, S)
    q = q0.copy()
    v = np.zeros(NDOF)
    acc = np.zeros(NDOF)
    qn = np.zeros(NDOF)
    b = np.zeros(NDOF)
    qb = np.zeros(NDOF)
    tmp = np.zeros(NDOF)
    tmp2 = np.zeros(NDOF)
    cq = np.zeros(NDOF)
    cv = np.zeros(NDOF)
    for j in range(NDOF):
        for i in range(NDOF):
            cq[i] += Cmat[j, i] * q[j]
    e = np.zeros(NE)
    en = np.zeros(NE)
    edn = np.zeros(NE)
    ed = np.zeros(NE)
    eb = np.zeros(NE)
    g = np.zeros(NE)
    gn = np.zeros(NE)
    gp = np.zeros(NE)
    s = np.zeros(NE)
    sn = np.zeros(NE)
    aux = np.zeros(ct.NAUX)
    # initial state: element coordinates, forces and accelerations
    for r in range(NE):
        acc_r = 0.0
        for m in range(b_nnz[r]):
            acc_r += b_val[r, m] * q[b_idx[r, m]]
        en[r] = acc_r
    ct.element_forces(en, edn, eoff, par, P, S, T, sn, aux)
    for i in range(NDOF):
        acc[i] = acc0[i]
    for r in range(NE):
        g[r] = kref[r] * en[r] - sn[r]
        gp[r] = g[r]
    status = OK
    steps = 0
    iters = 0
    maxit = 0
    umax = abs(q[S_DOF])
    amax = abs(acc[S_DOF] + ag[0])
    fmax = 0.0
    rc = 0.0
    rt = 0.0
    rw = 0.0
    acmax = abs(acc[0] + ag[0])
    flmax = 0.0
    crmax = 0.0
    qmin = 1.0e300
    qmin_t = 0.0
    qmin_i = -1.0
    unload_t = math.nan
    e_in = 0.0
    e_damp = 0.0
    e_hyst = 0.0
    e_cont = 0.0
    cutil = 0.0
    elat = 0.0
    for i in range(8):
        qr = aux[ct.A_Q + i] / Q0
        if qr < qmin:
            qmin = qr
            qmin_i = i
    if rec:
        _record(hist, 0, 0.0, q, v, acc, ag[0], sn, aux, Q0)
    for step in range(1, n):
        agi = ag[step]
        # right-hand side b = p + M (a0 q + a2 v + a) + C (a1 q + v)
        for i in range(NDOF):
            b[i] = (
                fgrav[i]
                - lat[i] * agi
                + mass[i] * (a0 * q[i] + a2 * v[i] + acc[i])
                + a1 * cq[i]
                + cv[i]
            )
        # qb = Kinv b as a sum of rows (Kinv is symmetric): independent lanes, vectorisable
        for i in range(NDOF):
            qb[i] = 0.0
        for j in range(NDOF):
            bj = b[j]
            for i in range(NDOF):
                qb[i] += Kinv[j, i] * bj
        for r in range(NE):
            x = 0.0
            for m in range(b_nnz[r]):
                x += b_val[r, m] * qb[b_idx[r, m]]
            eb[r] = x
        # modified Newton in element space, predictor: last step's g
        ok = False
        for it in range(max_iter):
            for r in range(NE):
                e[r] = eb[r]
            for c in range(NE):
                gc = g[c]
                if gc != 0.0:  # open stoppers and a linear structure spring give g = 0
                    for r in range(NE):
                        e[r] += R[c, r] * gc  # R is symmetric
            for r in range(NE):
                ed[r] = a1 * (e[r] - en[r]) - edn[r]
            ct.element_forces(e, ed, eoff, par, P, S, T, s, aux)
            iters += 1
            conv = True
            for r in range(NE):
                gnew = kref[r] * e[r] - s[r]
                if abs(gnew - g[r]) > tol * (Q0 + abs(s[r])):
                    conv = False
                gn[r] = gnew
            if conv:
                ok = True
                if it + 1 > maxit:
                    maxit = it + 1
                break
            for r in range(NE):
                g[r] = gn[r]
            if not math.isfinite(e[0] + e[E_LAT_]):
                break
        if not ok:
            status = DIVERGED
            break
        # full state: q = qb + W g  (g: the pseudo-forces that produced e)
        for i in range(NDOF):
            qn[i] = qb[i]
        for c in range(NE):
            gc = g[c]
            if gc != 0.0:
                for i in range(NDOF):
                    qn[i] += WT[c, i] * gc
        # energies (trapezoidal): seismic input, dampers, elements
        for i in range(NDOF):
            du = qn[i] - q[i]
            vnew = a1 * du - v[i]
            anew = a0 * du - a2 * v[i] - acc[i]
            e_in += -lat[i] * 0.5 * (ag[step - 1] + agi) * du
            tmp[i] = du
            tmp2[i] = 0.0
            v[i] = vnew
            acc[i] = anew
            q[i] = qn[i]
        # C du (C symmetric, row axpy); C q and C v are carried: C v_new = a1 C du - C v
        for j in range(NDOF):
            dj = tmp[j]
            for i in range(NDOF):
                tmp2[i] += Cmat[j, i] * dj
        x = 0.0
        for i in range(NDOF):
            x += tmp2[i] * tmp[i]
            cq[i] += tmp2[i]
            cv[i] = a1 * tmp2[i] - cv[i]
        e_damp += 0.5 * a1 * x  # (v_n + v_n+1)/2 = a1 du / 2
        for r in range(NE):
            w = 0.5 * (s[r] + sn[r]) * (e[r] - en[r])
            if r == E_STRUCT_:
                e_hyst += w
            else:
                e_cont += w
            sn[r] = s[r]
            edn[r] = ed[r]
            en[r] = e[r]
            # predictor of the next step: linear extrapolation of the pseudo-forces
            x = gn[r]
            g[r] = 2.0 * x - gp[r]
            gp[r] = x
        hy.commit(S, T)
        steps = step
        # peaks and outcomes
        us = q[S_DOF]
        if abs(us) > umax:
            umax = abs(us)
        x = abs(acc[S_DOF] + agi)
        if x > amax:
            amax = x
        x = abs(s[E_STRUCT_])
        if x > fmax:
            fmax = x
        x = abs(q[0] - us)
        if x > rc:
            rc = x
        for j in range(2):
            x = abs(q[5 + 5 * j] - us)
            if x > rt:
                rt = x
        for k in range(4):
            x = abs(q[15 + 4 * k] - us)
            if x > rw:
                rw = x
            x = abs(e[E_LAT_ + k])
            if x > elat:
                elat = x
            x = abs(aux[ct.A_FLANGE + k])
            if x > flmax:
                flmax = x
        x = abs(acc[0] + agi)
        if x > acmax:
            acmax = x
        t = step * dt
        for i in range(8):
            x = aux[ct.A_CREEP + i]
            if x > crmax:
                crmax = x
            muq = aux[ct.A_MUQ + i]
            if muq > 0.0 and math.isfinite(muq):
                u = x / muq
                if u > cutil:
                    cutil = u
            qr = aux[ct.A_Q + i] / Q0
            if qr < qmin:
                qmin = qr
                qmin_t = t
                qmin_i = i
            if qr <= 0.0 and status == OK:
                status = UNLOADED
                unload_t = t
        if rec:
            _record(hist, step, t, q, v, acc, agi, s, aux, Q0)
        if elat > derail_limit:
            status = DERAILED
            break
        lifted = False
        for i in range(8):
            if e[i] > lift_limit:
                lifted = True
        if lifted:
            status = DERAILED
            break
        if stop_on_unload and status == UNLOADED:
            break
    out[O_STATUS] = status
    out[O_STEPS] = steps
    out[O_UMAX] = umax
    out[O_URES] = q[S_DOF]
    out[O_AMAX] = amax
    out[O_FMAX] = fmax
    out[O_ITERS] = iters
    out[O_RC] = rc
    out[O_RT] = rt
    out[O_RW] = rw
    out[O_AC] = acmax
    out[O_FLANGE] = flmax
    out[O_CREEP] = crmax
    out[O_QMIN] = qmin
    out[O_QMIN_T] = qmin_t
    out[O_QMIN_I] = qmin_i
    out[O_UNLOAD_T] = unload_t
    out[O_E_IN] = e_in
    out[O_E_DAMP] = e_damp
    out[O_E_HYST] = e_hyst
    out[O_E_CONTACT] = e_cont
    out[O_CREEP_UTIL] = cutil
    out[O_MAXIT] = maxit
    out[O_ELAT] = elat
    for i in range(NDOF):
        q_out[i] = q[i]
        v_out[i] = v[i]


@njit(cache=True)
def _record(hist, i, t, q, v, acc, agi, s, aux, Q0):
    us = q[S_DOF]
    hist[0, i] = t
    hist[1, i] = us
    hist[2, i] = v[S_DOF]
    hist[3, i] = acc[S_DOF] + agi
    hist[4, i] = s[E_STRUCT_]
    hist[5, i] = q[0] - us
    hist[6, i] = q[5] - us
    hist[7, i] = q[15] - us
    hist[8, i] = acc[0] + agi
    hist[9, i] = acc[5] + agi
    hist[10, i] = acc[15] + agi
    hist[11, i] = aux[ct.A_FLANGE]
    hist[12, i] = aux[ct.A_CREEP_Y] + aux[ct.A_CREEP_Y + 1]
    rail = 0.0
    for k in range(4):
        rail -= aux[ct.A_FLANGE + k] + aux[ct.A_CREEP_Y + 2 * k] + aux[ct.A_CREEP_Y + 2 * k + 1]
    hist[13, i] = rail
    qm = 1e300
    for w in range(8):
        x = aux[ct.A_Q + w] / Q0
        hist[17 + w, i] = x
        if x < qm:
            qm = x
    hist[14, i] = qm
    hist[15, i] = s[ct.E_LSTOP]
    vs = 0.0
    for j in range(4):
        if abs(s[ct.E_VSTOP + j]) > abs(vs):
            vs = s[ct.E_VSTOP + j]
    hist[16, i] = vs


# ------------------------------------------------------------------------------ drivers
def _sparse_rows(vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of ``vectors`` (n, NDOF) as (index, value, count) arrays, at most 8 entries."""
    n = vectors.shape[0]
    idx = np.zeros((n, 8), dtype=np.int64)
    val = np.zeros((n, 8))
    nnz = np.zeros(n, dtype=np.int64)
    for r in range(n):
        nz = np.flatnonzero(vectors[r])
        if nz.size > 8:
            raise RuntimeError("element vector with more than 8 entries")
        idx[r, : nz.size] = nz
        val[r, : nz.size] = vectors[r, nz]
        nnz[r] = nz.size
    return idx, val, nnz


def reference_stiffness(model: Model, dt: float) -> np.ndarray:
    """Diagonal element stiffness in ``K_eff`` (N/m, N m/rad): static Hertz tangent, linear
    creep damping times 2/dt, the structure's K1 (stoppers: 0)."""
    p = model.par
    a1 = GAMMA / (BETA * dt)
    kref = np.zeros(NE)
    kref[ct.E_VERT : ct.E_VERT + 8] = p[ct.C_KH0]
    kref[ct.E_LAT : ct.E_LAT + 4] = 2.0 * p[ct.C_F22] / p[ct.C_V] * a1 + p[ct.C_KLAT_LIN]
    kref[ct.E_YAW : ct.E_YAW + 4] = 2.0 * p[ct.C_B0] ** 2 * p[ct.C_F11] / p[ct.C_V] * a1
    kref[ct.E_STRUCT] = model.P_hy[hy.P_K1]
    return kref


@dataclass
class Prepared:
    """Step-size dependent arrays of the kernel (see :func:`prepare`)."""

    model: Model
    dt: float
    q0: np.ndarray
    e0: np.ndarray
    Q_static: np.ndarray
    eoff: np.ndarray
    kref: np.ndarray
    Kinv: np.ndarray
    WT: np.ndarray
    R: np.ndarray
    sparse_b: tuple
    C: np.ndarray


def prepare(model: Model, dt: float) -> Prepared:
    """Static equilibrium, the effective matrix K_eff and its inverse for step ``dt`` (s)."""
    q0, e0, aux = static_equilibrium(model)
    eoff = np.zeros(NE)
    eoff[ct.E_LSTOP :] = e0[ct.E_LSTOP :]
    kref = reference_stiffness(model, dt)
    a0 = 1.0 / (BETA * dt * dt)
    a1 = GAMMA / (BETA * dt)
    B = model.B
    Keff = np.diag(a0 * model.mass) + a1 * model.C + model.K + (B * kref) @ B.T
    Kinv = np.linalg.inv(Keff)
    Kinv = 0.5 * (Kinv + Kinv.T)
    W = Kinv @ B
    R = B.T @ W
    R = 0.5 * (R + R.T)
    return Prepared(
        model=model,
        dt=dt,
        q0=q0,
        e0=e0,
        Q_static=aux[ct.A_Q : ct.A_Q + 8].copy(),
        eoff=eoff,
        kref=kref,
        Kinv=np.ascontiguousarray(Kinv),
        WT=np.ascontiguousarray(W.T),
        R=np.ascontiguousarray(R),
        sparse_b=_sparse_rows(B.T),
        C=np.ascontiguousarray(model.C),
    )


def simulate(
    prep: Prepared,
    ag: np.ndarray,
    record: bool = False,
    stop_on_unload: bool = False,
    tol: float = TOL,
    max_iter: int = MAX_ITER,
) -> DetailedResult:
    """Run the kernel for ground acceleration samples ``ag`` (m/s^2) at the prepared dt."""
    m = prep.model
    dt = prep.dt
    ag = np.ascontiguousarray(ag, dtype=np.float64)
    n = ag.size
    hist = np.zeros((NHIST, n) if record else (NHIST, 1))
    out = np.zeros(NOUT)
    q0 = prep.q0.copy()
    s0, _ = _forces(m, prep.e0, np.zeros(NE), prep.eoff)
    acc0 = (m.fgrav - m.lat * ag[0] - m.K @ q0 - m.B @ s0) / m.mass
    q_end = np.zeros(NDOF)
    v_end = np.zeros(NDOF)
    bi, bv, bn = prep.sparse_b
    detailed_kernel(
        ag,
        dt,
        m.mass,
        m.lat,
        m.fgrav,
        prep.Kinv,
        prep.WT,
        prep.R,
        prep.kref,
        bi,
        bv,
        bn,
        prep.C,
        m.par,
        prep.eoff,
        m.P_hy,
        q0,
        acc0,
        tol,
        max_iter,
        m.vehicle.derail_limit,
        math.inf if m.keep_on_track else m.vehicle.lift_limit,
        stop_on_unload,
        record,
        hist,
        out,
        q_end,
        v_end,
    )
    status = STATUS_NAMES[int(out[O_STATUS])]
    steps = int(out[O_STEPS])
    # energy balance: seismic input + gravity work = kinetic + strain + damping + elements
    e_kin = 0.5 * float(np.sum(m.mass * v_end**2))
    e_strain = 0.5 * float(q_end @ m.K @ q_end - q0 @ m.K @ q0)
    e_grav = float(m.fgrav @ (q_end - q0))
    e_in = out[O_E_IN]
    absorbed = e_kin + e_strain + out[O_E_DAMP] + out[O_E_HYST] + out[O_E_CONTACT]
    scale = max(abs(e_in), out[O_E_DAMP], 1e-300)
    err = abs(e_in + e_grav - absorbed) / scale
    history = None
    if record:
        k = steps + 1
        history = {name: hist[j, :k].copy() for j, name in enumerate(HIST_NAMES)}
    return DetailedResult(
        max_disp_m=out[O_UMAX],
        residual_disp_m=out[O_URES],
        max_abs_acc_m_s2=out[O_AMAX],
        status=status,
        n_steps=steps,
        dt=dt,
        max_force_N=out[O_FMAX],
        newton_iterations=int(out[O_ITERS]),
        energy={
            "input": e_in,
            "gravity": e_grav,
            "kinetic": e_kin,
            "strain": e_strain,
            "damping": out[O_E_DAMP],
            "hysteretic": out[O_E_HYST],
            "contact": out[O_E_CONTACT],
            "error": err,
        },
        history=history,
        max_rel_disp_carbody_m=out[O_RC],
        max_rel_disp_truck_m=out[O_RT],
        max_rel_disp_wheelset_m=out[O_RW],
        max_carbody_acc_m_s2=out[O_AC],
        max_flange_force_N=out[O_FLANGE],
        max_creep_force_N=out[O_CREEP],
        min_wheel_load_ratio=out[O_QMIN],
        min_wheel_load_time_s=out[O_QMIN_T],
        min_wheel_load_wheel=int(out[O_QMIN_I]),
        unloaded_time_s=out[O_UNLOAD_T],
        max_rel_wheel_rail_m=out[O_ELAT],
        max_creep_utilisation=out[O_CREEP_UTIL],
        max_newton_iterations=int(out[O_MAXIT]),
        keep_on_track=m.keep_on_track,
    )


def default_dt(motion: Motion) -> float:
    """Default step of the detailed model, s: min(1e-3 s, motion dt) (docs/dt-convergence.md)."""
    return min(DEFAULT_DT, motion.dt)


def run_detailed(
    structure: Structure,
    motion: Motion,
    vehicle: Vehicle | None = None,
    dt: float | None = None,
    record: bool = False,
    keep_on_track: bool = False,
) -> DetailedResult:
    """Response of the structure carrying one detailed 31-DOF car to ``motion``.

    ``dt`` (s) defaults to :func:`default_dt`; the motion is linearly interpolated onto it.
    ``keep_on_track`` holds the wheels to the rails (no lift-off; the paper's assumption).
    The run starts from the static equilibrium under gravity. Returns a
    :class:`~solver.result.DetailedResult` (SI units); ``status`` is ``"ok"``,
    ``"wheel_unloaded"`` (a wheel load reached zero; the run went on), ``"derailed"`` (lateral
    wheel-rail displacement beyond ``vehicle.derail_limit``, or a wheel lifted above
    ``vehicle.lift_limit`` — the car overturns; stopped there, peaks kept) or ``"diverged"``.
    """
    if not isinstance(structure, Structure):
        raise ValueError("structure: expected a solver.Structure")
    if not isinstance(motion, Motion):
        raise ValueError("motion: expected a solver.Motion")
    vehicle = Vehicle.shinkansen() if vehicle is None else vehicle
    if not isinstance(vehicle, Vehicle):
        raise ValueError("vehicle: expected a solver.Vehicle or None")
    dt = default_dt(motion) if dt is None else check_dt(dt)
    model = assemble(vehicle, structure, keep_on_track=bool(keep_on_track))
    prep = prepare(model, dt)
    return simulate(prep, motion.resampled(dt), record=record)


# ---------------------------------------------------------------------- linearised system
def linearized_matrices(
    vehicle: Vehicle | None = None, structure: Structure | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M, C, K (32 x 32, or 31 x 31 with the rails fixed; K not symmetric) of the model
    linearised at the static state.

    Contacts: Hertz by its static tangent, creep linear (Kalker, lateral and longitudinal with
    the conicity coupling), no flange contact, stoppers open; the structure by K1 and its
    dashpot (``structure=None``: the rails fixed and the structure DOF removed).
    """
    vehicle = Vehicle.shinkansen() if vehicle is None else vehicle
    m = assemble(vehicle, structure)
    p = m.par
    B = m.B
    K = m.K.copy()
    C = m.C.copy()
    kh0, f11, f22, V = p[ct.C_KH0], p[ct.C_F11], p[ct.C_F22], p[ct.C_V]
    r0, b0, lam = p[ct.C_R0], p[ct.C_B0], p[ct.C_LAMBDA]
    for i in range(8):
        K += kh0 * np.outer(B[:, i], B[:, i])
    for k in range(4):
        by = B[:, ct.E_LAT + k]
        bp = B[:, ct.E_YAW + k]
        C += 2.0 * f22 / V * np.outer(by, by)
        K += -2.0 * f22 * np.outer(by, bp)
        C += 2.0 * b0**2 * f11 / V * np.outer(bp, bp)
        K += 2.0 * b0 * f11 * lam / r0 * np.outer(bp, by)
    M = np.diag(m.mass)
    if structure is None:  # rails fixed: the 31 DOFs of the car only
        return M[:S_DOF, :S_DOF], C[:S_DOF, :S_DOF], K[:S_DOF, :S_DOF]
    K[S_DOF, S_DOF] += m.P_hy[hy.P_K1]
    return M, C, K


def modes(
    vehicle: Vehicle | None = None, structure: Structure | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Damped natural frequencies (Hz) and damping ratios of the linearised model.

    Oscillatory modes only (one per complex-conjugate pair), sorted by frequency.
    """
    M, C, K = linearized_matrices(vehicle, structure)
    return modes_of(M, C, K)


def modes_of(M: np.ndarray, C: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies (Hz, undamped |lambda|/2pi) and damping ratios of M x'' + C x' + K x = 0."""
    import scipy.linalg

    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    lam = scipy.linalg.eigvals(A)
    lam = lam[lam.imag > 1e-9]
    wn = np.abs(lam)
    order = np.argsort(wn)
    wn = wn[order]
    zeta = -lam.real[order] / wn
    return wn / (2.0 * np.pi), zeta
