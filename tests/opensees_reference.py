"""The OpenSeesPy reference SDOF shared by the verification test and bench/bench_sdof.py.

Steel01 (b = 0.1) + Viscous on a zeroLength element under UniformExcitation, Newmark 1/2-1/4,
Newton — the same mass, stiffness, yield force, dashpot and step as railquake's bilinear SDOF.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from solver import Motion, Structure

DT = 0.01  # s


@contextmanager
def quiet() -> Iterator[None]:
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


def build(ops: Any, s: Structure, ag: np.ndarray, dt: float = DT) -> None:
    """The OpenSees model of structure ``s`` under ground acceleration ag (m/s^2, step dt s)."""
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)
    ops.node(2, 0.0)
    ops.fix(1, 1)
    ops.mass(2, s.M)
    ops.uniaxialMaterial("Steel01", 1, s.P_y, s.K1, 0.1)
    ops.uniaxialMaterial("Viscous", 2, s.c, 1.0)
    ops.element("zeroLength", 1, 1, 2, "-mat", 1, 2, "-dir", 1, 1)
    ops.timeSeries("Path", 1, "-dt", dt, "-values", *ag.tolist())
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.test("NormUnbalance", 1e-9 * s.P_y, 50)
    ops.algorithm("Newton")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")


def peak_stepwise(ops: Any, s: Structure, ag: np.ndarray, dt: float = DT) -> float:
    """Peak |u| (m), one ``analyze(1)`` per step to track it."""
    build(ops, s, ag, dt)
    peak = 0.0
    for _ in range(ag.size - 1):
        if ops.analyze(1, dt) != 0:
            raise RuntimeError("OpenSees did not converge")
        peak = max(peak, abs(ops.nodeDisp(2, 1)))
    return peak


def final_disp_batch(ops: Any, s: Structure, ag: np.ndarray, dt: float = DT) -> float:
    """|u| at the end (m) after a single ``analyze(n)`` call: OpenSees' fastest path."""
    build(ops, s, ag, dt)
    if ops.analyze(ag.size - 1, dt) != 0:
        raise RuntimeError("OpenSees did not converge")
    return abs(ops.nodeDisp(2, 1))


def random_cases(n: int, seed: int = 20260) -> list[tuple[Structure, Motion]]:
    """n bilinear (structure, motion) pairs: T_eq 0.2-2 s, k_hy 0.2-0.6, damping 0-5 %, and
    either a sine (period 0.3-3 s, 200-1500 gal) or a random-phase broadband burst, 10-15 s
    long, sampled at DT."""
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
