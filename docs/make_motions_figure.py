"""Draw docs/motions-spectra.png: the 24 design motions' 5 %-damped spectra against targets.

Run ``.venv/bin/python docs/make_motions_figure.py`` (uses the motion cache; set
``RAILQUAKE_CACHE_DIR`` to use another). Also prints, per motion, the PGA, the 5-95 % duration
and the max misfit over 0.1-3 s, the suite's worst misfit and the time taken (generation time
if the cache directory is empty, e.g. ``RAILQUAKE_CACHE_DIR=$(mktemp -d)``).
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from solver import design_motions as dm  # noqa: E402
from solver.spectrum import elastic  # noqa: E402
from solver.units import GAL  # noqa: E402

OUT = Path(__file__).resolve().parent / "motions-spectra.png"
PERIODS = np.geomspace(0.02, 5.0, 400)


def main() -> None:
    """Draw the grid (3 levels x 8 ground classes) and print the figures."""
    cached = sum(dm._cache_path(n).is_file() for n in dm.NAMES)
    dm.generate("L2-II/G1")  # compile the numba kernels outside the timing
    t0, c0 = time.perf_counter(), time.process_time()
    suite = dm.design_suite()
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    fig, axes = plt.subplots(3, 8, figsize=(22, 9), sharex=True, layout="constrained")
    worst = 0.0
    for r, level in enumerate(dm.LEVELS):
        for c, ground in enumerate(dm.GROUNDS):
            name = f"{level}/{ground}"
            m = suite[name]
            tg = dm.target(name)
            ax = axes[r, c]
            sa = elastic(m.acc, m.dt, PERIODS, 0.05).sa / GAL
            goal = tg.at(PERIODS)
            band = (PERIODS >= 0.1) & (PERIODS <= 3.0)
            ax.fill_between(PERIODS[band], 0.85 * goal[band], 1.15 * goal[band], color="0.85", lw=0)
            ax.loglog(PERIODS, goal, "k--", lw=0.9)
            ax.loglog(PERIODS, sa, color="tab:blue", lw=0.9)
            est = tg.summary.startswith("estimate")
            ax.set_title(
                f"{name}  PGA {m.pga_gal:.0f} gal" + ("  (est.)" if est else ""), fontsize=9
            )
            ax.grid(alpha=0.3, which="both")
            ax.tick_params(labelsize=7)
            if c == 0:
                ax.set_ylabel("Sa gal (5 %)")
            if r == 2:
                ax.set_xlabel("period s")
            worst = max(worst, m.meta["max_misfit"])
            print(
                f"{name:9s} PGA {m.pga_gal:6.0f} gal (target {tg.pga_gal:5.0f})  "
                f"5-95% {m.meta['d5_95_s']:5.1f} s  misfit {100 * m.meta['max_misfit']:4.1f} %"
            )
    fig.suptitle(
        "railquake design motions: spectra (blue) against targets (dashed), "
        f"grey band = target ±15 % over 0.1-3 s; worst misfit {100 * worst:.1f} %"
    )
    fig.savefig(OUT, dpi=80)
    print(f"worst misfit over 0.1-3 s: {100 * worst:.1f} %  -> {OUT}")
    how = "generated" if cached == 0 else f"loaded ({cached} of 24 from the cache)"
    print(f"24 motions {how} in {elapsed:.2f} s wall, {cpu:.2f} s CPU (cache: {dm.cache_dir()})")


if __name__ == "__main__":
    main()
