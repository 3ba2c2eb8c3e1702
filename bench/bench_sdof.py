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
from pathlib import Path

import numpy as np

from solver import run_simplified
from solver.simplified import MAX_ITER, TOL, sdof_kernel

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from opensees_reference import (  # noqa: E402  (the verification test's reference model)
    DT,
    final_disp_batch,
    peak_stepwise,
    quiet,
    random_cases,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    import openseespy.opensees as ops

    cs = random_cases(args.cases, seed=7)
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
        return [peak_stepwise(ops, s, ag) for s, ag, _ in inputs]

    def os_batch():
        return [final_disp_batch(ops, s, ag) for s, ag, _ in inputs]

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
