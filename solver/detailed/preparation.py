"""Preparing a run of the detailed model: the static state under gravity
(:func:`static_equilibrium`) and the step-size dependent arrays of the kernel (:func:`prepare`
-> :class:`Prepared`: the effective matrix K_eff, its inverse, the element-space matrix R and
the sparse element vectors). The method is described in :mod:`solver.detailed`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver import contact as ct
from solver import hysteresis as hy
from solver.detailed.assembly import Model
from solver.detailed.kernel import BETA, GAMMA
from solver.detailed.layout import NDOF, NE


# ------------------------------------------------------------------------- static state
def element_forces_at(
    model: Model, e: np.ndarray, ed: np.ndarray, eoff: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Element forces ``s`` (NE,) and contact outputs ``aux`` at coordinates ``e``, rates ``ed``,
    from the structure spring's virgin state (:func:`solver.contact.element_forces`)."""
    S = np.empty(hy.NSTATE)
    T = np.empty(hy.NSTATE)
    hy.init_state(model.P_hy, S)
    s = np.zeros(NE)
    aux = ct.empty_aux()
    ct.element_forces(e, ed, eoff, model.par, model.P_hy, S, T, s, aux)
    return s, aux


def static_equilibrium(
    model: Model, tol: float = 1e-10, max_iter: int = 50
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        s, aux = element_forces_at(model, e, zeros, eoff)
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


# ------------------------------------------------------------------- step-size dependent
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
    sparse_b: tuple[np.ndarray, np.ndarray, np.ndarray]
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
