"""Bilinear SDOF against OpenSeesPy: Steel01 (b = 0.1), zeroLength, Newmark 1/2-1/4, Newton.

Same mass, initial stiffness, yield force, dashpot, step and Newmark parameters; peak
displacement within 0.5 % on 36 randomised cases (fixed seed), most of them yielding.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

import numpy as np
import openseespy.opensees as ops  # a dev dependency: a missing library must fail, not skip

from solver import Motion, Structure, run_simplified

DT = 0.01
N_CASES = 36


@contextmanager
def _quiet():
    """Silence OpenSees' C-level stdout/stderr chatter (file descriptors 1 and 2)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def opensees_peak(mass: float, k1: float, f_y: float, c: float, ag: np.ndarray, dt: float) -> float:
    """Peak |u| (m) of the OpenSees bilinear SDOF under ground acceleration ag (m/s^2)."""
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)
    ops.node(2, 0.0)
    ops.fix(1, 1)
    ops.mass(2, mass)
    ops.uniaxialMaterial("Steel01", 1, f_y, k1, 0.1)
    ops.uniaxialMaterial("Viscous", 2, c, 1.0)
    ops.element("zeroLength", 1, 1, 2, "-mat", 1, 2, "-dir", 1, 1)
    ops.timeSeries("Path", 1, "-dt", dt, "-values", *ag.tolist())
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.test("NormUnbalance", 1e-9 * f_y, 50)
    ops.algorithm("Newton")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")
    peak = 0.0
    for _ in range(ag.size - 1):
        if ops.analyze(1, dt) != 0:
            raise RuntimeError("OpenSees did not converge")
        peak = max(peak, abs(ops.nodeDisp(2, 1)))
    return peak


def random_cases(n: int, seed: int = 20260) -> list[tuple[Structure, Motion]]:
    """n (structure, motion) pairs: T_eq 0.2-2 s, k_hy 0.2-0.6, damping 0-5 %, and either a
    sine (period 0.3-3 s, 200-1500 gal) or a random-phase broadband burst, 10-15 s long."""
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n):
        T = float(rng.uniform(0.2, 2.0))
        k_hy = float(rng.uniform(0.2, 0.6))
        s = Structure(
            T_eq=T,
            w_s=float(rng.uniform(60.0, 250.0)),
            k_hy=k_hy,
            k_hmax=k_hy,
            hysteresis="bilinear",
            damping=float(rng.uniform(0.0, 0.05)),
        )
        if i % 2 == 0:
            period = float(rng.uniform(0.3, 3.0))
            cycles = max(2, int(10.0 / period))
            m = Motion.sine(period, float(rng.uniform(200, 1500)), cycles=cycles, dt=DT)
        else:
            t = np.arange(int(12.0 / DT) + 1) * DT
            freqs = rng.uniform(0.3, 5.0, 8)
            phases = rng.uniform(0, 2 * np.pi, 8)
            env = np.sin(np.pi * t / t[-1]) ** 2
            acc = env * np.sum(np.sin(2 * np.pi * freqs[:, None] * t + phases[:, None]), axis=0)
            acc *= rng.uniform(300, 1200) / np.max(np.abs(acc))
            m = Motion.from_array(acc, DT, unit="gal", name=f"burst{i}")
        cases.append((s, m))
    return cases


def test_bilinear_matches_opensees():
    cases = random_cases(N_CASES)
    errors = []
    ductility = []
    with _quiet():
        ops.logFile(os.devnull, "-noEcho")
        for s, m in cases:
            res = run_simplified(s, m, dt=DT)
            assert res.status == "ok"
            ref = opensees_peak(s.M, s.K1, s.P_y, s.c, m.acc, DT)
            errors.append(res.max_disp_m / ref - 1.0)
            ductility.append(res.max_disp_m / s.d_y)
        ops.wipe()
    errors = np.abs(errors)
    ductility = np.array(ductility)
    assert np.sum(ductility > 1.0) >= 0.75 * N_CASES, ductility  # most cases yield
    assert np.max(ductility) > 5.0
    assert np.max(errors) < 0.005, (np.max(errors), int(np.argmax(errors)))
