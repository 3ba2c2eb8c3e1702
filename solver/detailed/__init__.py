"""Detailed train model (docs/architecture.md §4.3-4.5): one 31-DOF car on the structure SDOF.

Modules: :mod:`~solver.detailed.layout` (DOF numbering, the kernel's status, output and history
slots), :mod:`~solver.detailed.assembly` (masses, linear springs and dampers, element vectors,
contact parameters), :mod:`~solver.detailed.preparation` (static state, the step-size
dependent matrices), :mod:`~solver.detailed.kernel` (the numba time-stepping kernel),
:mod:`~solver.detailed.driver` (:func:`run_detailed`, :func:`simulate`, the result) and
:mod:`~solver.detailed.modal` (linearised system and modes). Every name below is importable
from ``solver.detailed`` itself.

DOFs: see :mod:`solver.detailed.layout` (32, SI; the structure is DOF 31).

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

from solver.detailed.assembly import Model, assemble
from solver.detailed.driver import DEFAULT_DT, default_dt, run_detailed, simulate
from solver.detailed.kernel import BETA, FASTMATH, GAMMA, MAX_ITER, TOL, detailed_kernel
from solver.detailed.layout import (
    CARBODY,
    DERAILED,
    DIVERGED,
    HIST_NAMES,
    LAT_DOFS,
    NDOF,
    NE,
    NHIST,
    NOUT,
    O_AC,
    O_AMAX,
    O_CREEP,
    O_CREEP_UTIL,
    O_E_CONTACT,
    O_E_DAMP,
    O_E_HYST,
    O_E_IN,
    O_ELAT,
    O_FLANGE,
    O_FMAX,
    O_ITERS,
    O_MAXIT,
    O_QMIN,
    O_QMIN_I,
    O_QMIN_T,
    O_RC,
    O_RT,
    O_RW,
    O_STATUS,
    O_STEPS,
    O_UMAX,
    O_UNLOAD_T,
    O_URES,
    OK,
    S_DOF,
    STATUS_NAMES,
    UNLOADED,
    VERT_DOFS,
    truck_dof,
    wheelset_dof,
)
from solver.detailed.modal import linearized_matrices, modes, modes_of
from solver.detailed.preparation import (
    Prepared,
    element_forces_at,
    prepare,
    reference_stiffness,
    static_equilibrium,
)
from solver.vehicle import Vehicle

__all__ = [
    "BETA",
    "CARBODY",
    "DEFAULT_DT",
    "DERAILED",
    "DIVERGED",
    "FASTMATH",
    "GAMMA",
    "HIST_NAMES",
    "LAT_DOFS",
    "MAX_ITER",
    "NDOF",
    "NE",
    "NHIST",
    "NOUT",
    "O_AC",
    "O_AMAX",
    "O_CREEP",
    "O_CREEP_UTIL",
    "O_ELAT",
    "O_E_CONTACT",
    "O_E_DAMP",
    "O_E_HYST",
    "O_E_IN",
    "O_FLANGE",
    "O_FMAX",
    "O_ITERS",
    "O_MAXIT",
    "O_QMIN",
    "O_QMIN_I",
    "O_QMIN_T",
    "O_RC",
    "O_RT",
    "O_RW",
    "O_STATUS",
    "O_STEPS",
    "O_UMAX",
    "O_UNLOAD_T",
    "O_URES",
    "OK",
    "S_DOF",
    "STATUS_NAMES",
    "TOL",
    "UNLOADED",
    "VERT_DOFS",
    "Model",
    "Prepared",
    "Vehicle",
    "assemble",
    "default_dt",
    "detailed_kernel",
    "element_forces_at",
    "linearized_matrices",
    "modes",
    "modes_of",
    "prepare",
    "reference_stiffness",
    "run_detailed",
    "simulate",
    "static_equilibrium",
    "truck_dof",
    "wheelset_dof",
]
