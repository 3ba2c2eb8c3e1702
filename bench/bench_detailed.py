"""Speed of the detailed model: microseconds per step and real-time factor at the default dt.

Usage: ``.venv/bin/python bench/bench_detailed.py [--repeats N]``. Cases: a 10-cycle sine at
T_in = 1 s (200 gal, + 5 s free vibration) and a 60 s band-limited random motion (300 gal
PGA, seeded), on T_eq = 0.5 s, w_s = 18 kN/m. Reported: the median over the repeats of the
kernel time (``simulate``) and of a whole ``run_detailed`` call (assembly, static equilibrium,
matrix inversion, kernel); real-time factor = simulated seconds / CPU seconds (one core).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from solver import Motion, Structure, run_detailed
from solver import detailed as d


def random_motion(duration: float = 60.0, pga_gal: float = 300.0, seed: int = 1) -> Motion:
    """Band-limited (0.3-10 Hz) Gaussian noise with a 5 s ramp, scaled to ``pga_gal``."""
    dt = 0.01
    n = int(duration / dt) + 1
    rng = np.random.default_rng(seed)
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, dt)
    spec[(f < 0.3) | (f > 10.0)] = 0.0
    acc = np.fft.irfft(spec, n)
    t = np.arange(n) * dt
    acc *= np.minimum(1.0, t / 5.0) * np.minimum(1.0, (duration - t) / 5.0)
    acc *= pga_gal / np.max(np.abs(acc))
    return Motion.from_array(acc, dt, unit="gal", name="random60")


def bench(motion: Motion, repeats: int) -> dict[str, float | str]:
    st = Structure(T_eq=0.5, w_s=18.0)
    dt = d.default_dt(motion)
    prep = d.prepare(d.assemble(d.Vehicle.shinkansen(), st), dt)
    ag = motion.resampled(dt)
    res = d.simulate(prep, ag)  # compile / warm up
    kern, full = [], []
    for _ in range(repeats):
        t0 = time.process_time()
        res = d.simulate(prep, ag)
        kern.append(time.process_time() - t0)
        t0 = time.process_time()
        run_detailed(st, motion)
        full.append(time.process_time() - t0)
    steps = ag.size - 1
    tk, tf = statistics.median(kern), statistics.median(full)
    return {
        "steps": steps,
        "us_per_step_min": min(kern) / steps * 1e6,
        "us_per_step": tk / steps * 1e6,
        "rt_factor": steps * dt / tk,
        "us_per_step_full": tf / steps * 1e6,
        "rt_factor_full": steps * dt / tf,
        "iters_per_step": res.newton_iterations / max(res.n_steps, 1),
        "status": res.status,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    cases = {
        "sine T_in=1 s, 10 cycles, 200 gal": Motion.sine(1.0, 200.0),
        "random 60 s, 300 gal": random_motion(),
    }
    print(f"detailed model, dt = {d.DEFAULT_DT} s, median of {args.repeats} (CPU time)")
    print(f"machine load average (1 min): {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for name, m in cases.items():
        r = bench(m, args.repeats)
        print(
            f"{name:36s} {r['steps']:6d} steps  kernel {r['us_per_step']:5.2f} us/step "
            f"({r['rt_factor']:4.0f}x real time; best {r['us_per_step_min']:4.2f})  "
            f"run_detailed {r['us_per_step_full']:5.2f} "
            f"us/step ({r['rt_factor_full']:4.0f}x)  {r['iters_per_step']:.2f} it/step  "
            f"[{r['status']}]"
        )


if __name__ == "__main__":
    main()
