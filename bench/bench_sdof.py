"""Speed of the bilinear SDOF: railquake's numba kernel against OpenSeesPy, in one process.

The same N bilinear cases (random structures, sines and broadband bursts at dt = 0.01 s,
fixed seed) run through

* ``kernel``: :func:`solver.simplified.sdof_kernel` called directly (the study's hot path);
* ``run_simplified``: the public entry point, with resampling and the Result;
* ``opensees-loop``: OpenSeesPy, Steel01 (b = 0.1) + Viscous on a zeroLength element,
  UniformExcitation, Newmark 1/2-1/4, Newton, one ``analyze(1)`` per step to track the peak
  (what the verification test does; includes building the model);
* ``opensees-batch``: the same model but one ``analyze(n)`` call (no peak tracking: a lower
  bound on OpenSees' time).

Prints steps per second for each (median of the repeats, measured as CPU time of this
process so that other load on a shared machine matters less; wall clock alongside) and the
ratios to OpenSees.
Usage: ``.venv/bin/python bench/bench_sdof.py [--cases 20] [--repeats 9]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from contextlib import contextmanager

import numpy as np

from solver import Motion, Structure, run_simplified
from solver.simplified import MAX_ITER, TOL, sdof_kernel

DT = 0.01


@contextmanager
def quiet():
    """Silence OpenSees' C-level output on file descriptors 1 and 2."""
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


def cases(n: int, seed: int = 7) -> list[tuple[Structure, Motion]]:
    """n bilinear (structure, motion) pairs; motions 12-15 s at dt = 0.01 s."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        k_hy = float(rng.uniform(0.2, 0.6))
        s = Structure(
            T_eq=float(rng.uniform(0.2, 2.0)),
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
            acc = np.sin(np.pi * t / t[-1]) ** 2 * np.sum(
                np.sin(2 * np.pi * freqs[:, None] * t + phases[:, None]), axis=0
            )
            m = Motion.from_array(acc * rng.uniform(300, 1200) / np.max(np.abs(acc)), DT)
        out.append((s, m))
    return out


def opensees_build(ops, s: Structure, ag: np.ndarray) -> None:
    """The OpenSees model of structure s under ground acceleration ag (m/s^2, step DT)."""
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)
    ops.node(2, 0.0)
    ops.fix(1, 1)
    ops.mass(2, s.M)
    ops.uniaxialMaterial("Steel01", 1, s.P_y, s.K1, 0.1)
    ops.uniaxialMaterial("Viscous", 2, s.c, 1.0)
    ops.element("zeroLength", 1, 1, 2, "-mat", 1, 2, "-dir", 1, 1)
    ops.timeSeries("Path", 1, "-dt", DT, "-values", *ag.tolist())
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.test("NormUnbalance", 1e-9 * s.P_y, 50)
    ops.algorithm("Newton")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")


def run_opensees_loop(ops, s: Structure, ag: np.ndarray) -> float:
    opensees_build(ops, s, ag)
    peak = 0.0
    for _ in range(ag.size - 1):
        if ops.analyze(1, DT) != 0:
            raise RuntimeError("OpenSees did not converge")
        peak = max(peak, abs(ops.nodeDisp(2, 1)))
    return peak


def run_opensees_batch(ops, s: Structure, ag: np.ndarray) -> float:
    opensees_build(ops, s, ag)
    if ops.analyze(ag.size - 1, DT) != 0:
        raise RuntimeError("OpenSees did not converge")
    return abs(ops.nodeDisp(2, 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    import openseespy.opensees as ops

    cs = cases(args.cases)
    inputs = [(s, m.resampled(DT), s.hysteresis_params()) for s, m in cs]
    steps = sum(ag.size - 1 for _, ag, _ in inputs)
    hist = np.zeros((5, 0))

    def kernel():
        return [
            sdof_kernel(ag, DT, s.M, s.c, P, TOL, MAX_ITER, False, hist)[2] for s, ag, P in inputs
        ]

    def public():
        return [run_simplified(s, m, dt=DT).max_disp_m for s, m in cs]

    def os_loop():
        return [run_opensees_loop(ops, s, ag) for s, ag, _ in inputs]

    def os_batch():
        return [run_opensees_batch(ops, s, ag) for s, ag, _ in inputs]

    methods = {
        "kernel": kernel,
        "run_simplified": public,
        "opensees-loop": os_loop,
        "opensees-batch": os_batch,
    }
    with quiet():
        ops.logFile(os.devnull, "-noEcho")
        peaks_k = kernel()  # compile / warm up
        peaks_o = os_loop()
        os_batch()
        public()
        times: dict[str, list[float]] = {k: [] for k in methods}  # CPU time, s
        walls: dict[str, list[float]] = {k: [] for k in methods}  # wall-clock time, s
        for _ in range(args.repeats):  # interleaved, so load changes hit every method alike
            for name, fn in methods.items():
                w0 = time.perf_counter()
                t0 = time.process_time()
                fn()
                times[name].append(time.process_time() - t0)
                walls[name].append(time.perf_counter() - w0)
        ops.wipe()
    err = float(np.max(np.abs(np.array(peaks_k) / np.array(peaks_o) - 1)))
    rate = {k: steps / statistics.median(v) for k, v in times.items()}
    wall = {k: steps / statistics.median(v) for k, v in walls.items()}
    print(f"{args.cases} bilinear cases, {steps} steps, dt = {DT} s, {args.repeats} repeats")
    print(f"max |peak kernel / peak OpenSees - 1| = {err:.1e}")
    print("steps per second, median of the repeats (CPU time of this process; wall clock):")
    for name, r in rate.items():
        print(f"{name:>15}: {r / 1e6:8.3f} M steps/s   (wall {wall[name] / 1e6:8.3f} M steps/s)")
    for fast in ("kernel", "run_simplified"):
        for slow in ("opensees-loop", "opensees-batch"):
            per_repeat = [b / a for a, b in zip(times[fast], times[slow], strict=True)]
            print(
                f"ratio {fast} / {slow}: {rate[fast] / rate[slow]:6.1f}x"
                f" (median of per-repeat ratios {statistics.median(per_repeat):6.1f}x,"
                f" range {min(per_repeat):.0f}-{max(per_repeat):.0f}x)"
            )


if __name__ == "__main__":
    main()
