"""Assembly of the detailed model (:func:`assemble` -> :class:`Model`): lumped masses, the
linear springs and dampers of the suspension, the element vectors ``B`` of the nonlinear forces
and the contact parameters, all independent of the time step. The method is described in
:mod:`solver.detailed`; the static state and the step-size dependent matrices are built from
a :class:`Model` by :mod:`solver.detailed.preparation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solver import contact as ct
from solver import hysteresis as hy
from solver.detailed.layout import LAT_DOFS, NDOF, NE, S_DOF, VERT_DOFS, truck_dof, wheelset_dof
from solver.structure import Structure
from solver.units import G as GRAVITY
from solver.vehicle import Vehicle

#: a body point's displacement as DOF -> coefficient
PointRow = dict[int, float]


# ------------------------------------------------------------------------------ geometry
def _point_row(dof0: int, n_rot: int, r: tuple[float, float, float], axis: int) -> PointRow:
    """Coefficients of a body point's displacement along ``axis`` (0 x, 1 y, 2 z).

    The body has DOFs (y, z, roll, pitch, yaw) from ``dof0`` (``n_rot == 3``) or
    (y, z, roll, yaw) (a wheelset, ``n_rot == 2``, no pitch). ``r``: point offset from the
    centre of gravity, m. Small rotations: d = u + omega x r.
    """
    rx, ry, rz = r
    y, z, phi = dof0, dof0 + 1, dof0 + 2
    theta = dof0 + 3 if n_rot == 3 else None
    psi = dof0 + 4 if n_rot == 3 else dof0 + 3
    row: PointRow = {}

    def add(i: int | None, c: float) -> None:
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


def _rel(a: PointRow, b: PointRow) -> np.ndarray:
    """The DOF vector (NDOF,) of the displacement of point ``a`` relative to point ``b``."""
    v = np.zeros(NDOF)
    for i, c in a.items():
        v[i] += c
    for i, c in b.items():
        v[i] -= c
    return v


def _between(
    a0: int, ra: tuple[float, float, float], b0: int, rb: tuple[float, float, float], axis: int
) -> np.ndarray:
    """Relative displacement along ``axis`` of a point of body ``a0`` and one of body ``b0``
    (both with pitch: carbody and trucks)."""
    return _rel(_point_row(a0, 3, ra, axis), _point_row(b0, 3, rb, axis))


class _Lines:
    """The linear springs and dampers, each acting along one DOF vector, in assembly order."""

    def __init__(self) -> None:
        self.springs: list[np.ndarray] = []
        self.spring_k: list[float] = []
        self.dampers: list[np.ndarray] = []
        self.damper_c: list[float] = []

    def add(self, vec: np.ndarray, k: float = 0.0, c: float = 0.0) -> None:
        """A spring of stiffness ``k`` (N/m) and/or a damper ``c`` (N s/m) along ``vec``."""
        if k:
            self.springs.append(vec)
            self.spring_k.append(k)
        if c:
            self.dampers.append(vec)
            self.damper_c.append(c)

    def stiffness(self) -> np.ndarray:
        """K = sum k v v^T (NDOF x NDOF)."""
        Vk = np.array(self.springs, dtype=np.float64)
        return Vk.T @ (np.array(self.spring_k, dtype=np.float64)[:, None] * Vk)

    def damping(self) -> np.ndarray:
        """C = sum c v v^T (NDOF x NDOF)."""
        Vc = np.array(self.dampers, dtype=np.float64)
        return Vc.T @ (np.array(self.damper_c, dtype=np.float64)[:, None] * Vc)


# ------------------------------------------------------------------------------ assembly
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


def _masses(v: Vehicle) -> np.ndarray:
    """Lumped masses and inertias of the car's 31 DOFs (the structure's slot left at 0)."""
    mc, mt, mw = v.carbody_mass, v.truck_mass, v.wheelset_mass
    mass = np.zeros(NDOF)
    mass[0:5] = (mc, mc, v.carbody_Ix, v.carbody_Iy, v.carbody_Iz)
    for j in range(2):
        mass[truck_dof(j) : truck_dof(j) + 5] = (mt, mt, v.truck_Ix, v.truck_Iy, v.truck_Iz)
    for k in range(4):
        mass[wheelset_dof(k) : wheelset_dof(k) + 4] = (mw, mw, v.wheelset_Ix, v.wheelset_Iz)
    return mass


def _secondary(v: Vehicle, j: int, lines: _Lines, B: np.ndarray) -> None:
    """Carbody-truck j: air springs (and their vertical-stopper elements), yaw dampers, the
    lateral damper and the lateral-stopper element."""
    hc, ha, ht = v.carbody_cg_height, v.air_spring_height, v.truck_cg_height
    xt = (v.bogie_half_distance, -v.bogie_half_distance)[j]
    t0 = truck_dof(j)
    for side, sg in enumerate((1.0, -1.0)):
        ry = sg * v.air_spring_half_spacing
        pc = (xt, ry, ha - hc)
        pt = (0.0, ry, ha - ht)
        vz = _between(0, pc, t0, pt, 2)
        lines.add(vz, v.air_spring_kz, v.air_spring_cz)
        lines.add(_between(0, pc, t0, pt, 1), v.air_spring_ky)
        lines.add(_between(0, pc, t0, pt, 0), v.air_spring_kx)
        B[:, ct.E_VSTOP + 2 * j + side] = vz
    if v.yaw_damper_c > 0.0:
        for sg in (1.0, -1.0):
            ry = sg * v.yaw_damper_half_spacing
            lines.add(_between(0, (xt, ry, ha - hc), t0, (0.0, ry, ha - ht), 0), c=v.yaw_damper_c)
    hd = v.lateral_damper_height
    lines.add(_between(0, (xt, 0.0, hd - hc), t0, (0.0, 0.0, hd - ht), 1), c=v.lateral_damper_c)
    hs = v.lateral_stopper_height
    B[:, ct.E_LSTOP + j] = _between(0, (xt, 0.0, hs - hc), t0, (0.0, 0.0, hs - ht), 1)


def _primary(v: Vehicle, j: int, m: int, lines: _Lines, B: np.ndarray) -> None:
    """Truck j - wheelset k = 2j + m: axle springs, dampers and boxes; and the wheelset's
    contact elements (vertical per wheel, lateral and yaw per wheelset)."""
    r0, b0 = v.wheel_radius, v.contact_half_distance
    ht = v.truck_cg_height
    xw = (v.wheelbase_half, -v.wheelbase_half)[m]
    t0 = truck_dof(j)
    k = 2 * j + m
    w0 = wheelset_dof(k)
    for sg in (1.0, -1.0):
        ry = sg * v.axle_box_half_spacing
        pt = (xw, ry, r0 - ht)
        pw = (0.0, ry, 0.0)
        lines.add(
            _rel(_point_row(t0, 3, pt, 2), _point_row(w0, 2, pw, 2)),
            v.axle_spring_kz,
            v.axle_damper_cz,
        )
        lines.add(_rel(_point_row(t0, 3, pt, 1), _point_row(w0, 2, pw, 1)), v.axle_box_ky)
        lines.add(_rel(_point_row(t0, 3, pt, 0), _point_row(w0, 2, pw, 0)), v.axle_box_kx)
    for side, sg in enumerate((1.0, -1.0)):
        B[:, ct.E_VERT + 2 * k + side] = _rel(_point_row(w0, 2, (0.0, sg * b0, -r0), 2), {})
    B[:, ct.E_LAT + k] = _rel(_point_row(w0, 2, (0.0, 0.0, -r0), 1), {S_DOF: 1.0})
    B[w0 + 3, ct.E_YAW + k] = 1.0


def _contact_params(
    v: Vehicle, keep_on_track: bool, linear_contact: float | None
) -> tuple[np.ndarray, float]:
    """The parameter array of :func:`solver.contact.element_forces` and the static wheel load Q0
    (N)."""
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
    par[ct.C_R0] = v.wheel_radius
    par[ct.C_B0] = v.contact_half_distance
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
    return par, Q0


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
    mass = _masses(v)
    lines = _Lines()
    B = np.zeros((NDOF, NE))
    for j in range(2):
        _secondary(v, j, lines, B)
        for m in range(2):
            _primary(v, j, m, lines, B)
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
        lines.add(vec, c=c_s)
    par, Q0 = _contact_params(v, keep_on_track, linear_contact)
    return Model(
        vehicle=v,
        structure=structure,
        mass=mass,
        K=lines.stiffness(),
        C=lines.damping(),
        lat=lat,
        fgrav=fgrav,
        B=B,
        dampers=np.array(lines.dampers),
        damper_c=np.array(lines.damper_c),
        par=par,
        P_hy=P_hy,
        Q0=Q0,
        keep_on_track=keep_on_track,
        linear_contact=linear_contact is not None,
    )
