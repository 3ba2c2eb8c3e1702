"""Linear analysis of the detailed model: the system linearised at the static state
(:func:`linearized_matrices`) and its damped modes (:func:`modes`, :func:`modes_of`).
"""

from __future__ import annotations

import numpy as np

from solver import contact as ct
from solver import hysteresis as hy
from solver.detailed.assembly import assemble
from solver.detailed.layout import S_DOF
from solver.structure import Structure
from solver.vehicle import Vehicle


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
