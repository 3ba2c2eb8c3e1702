"""Generate docs/hysteresis.png: a displacement-controlled cyclic test of the three rules.

The same path drives each rule through :func:`solver.hysteresis.drive`: cycles of growing
amplitude (1, 2, 4, 6 d_y) with inner loops: after the +4 d_y peak the path reverses at
-1 d_y (force still negative: an unloading point U- on the negative side), at +2.5 d_y (an
unloading point U+ on the positive side), then makes a nested loop 0.8 -> 2.0 -> 1.2 (2.0 d_y
is a second, newer unloading point U+' inside U+) and reloads to 3 d_y: the reload passes
U+' and then U+ and goes on towards the peak on the line it left at U+ (the memory of rule
4). Then it heads to -4 d_y, reverses at -2.5 d_y and -3.5 d_y, before the +/-6 d_y cycle.
The colour runs from dark (start) to light (end).
Axes are normalised: d / d_y and f / P_y.
Usage: ``.venv/bin/python docs/make_hysteresis_figure.py [output.png]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from solver import Structure  # noqa: E402
from solver import hysteresis as hy  # noqa: E402

#: turning points of the cyclic test, in units of d_y
TURNS = [1, -1, 2, -2, 4, -1, 2.5, 0.8, 2.0, 1.2, 3.0, -4, -2.5, -3.5, 6, -6, 0]


def path(turns: list[float], step: float = 0.01) -> tuple[np.ndarray, list[int]]:
    """Piecewise-linear displacement path through ``turns`` (units of d_y) from 0, and the
    index of each turning point in it."""
    pts = [0.0, *turns]
    segs = [np.array([0.0])]
    idx = []
    n_tot = 1
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        n = max(1, int(np.ceil(abs(b - a) / step)))
        segs.append(np.linspace(a, b, n + 1)[1:])
        n_tot += n
        idx.append(n_tot - 1)
    return np.concatenate(segs), idx


def main(out: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.4), sharey=True)
    x, turn_idx = path(TURNS)
    for ax, kind in zip(axes, ("standard", "bilinear", "linear"), strict=True):
        s = Structure(T_eq=1.0, w_s=100.0, k_hy=0.5, k_hmax=0.6, hysteresis=kind)
        P = s.hysteresis_params()
        d = x * s.d_y
        f = np.empty(d.size)
        k = np.empty(d.size)
        hy.drive(P, d, f, k)
        y = f / s.P_y
        pts = np.column_stack([x, y])
        lc = LineCollection(np.stack([pts[:-1], pts[1:]], axis=1), cmap="viridis", lw=1.4)
        lc.set_array(np.linspace(0.0, 0.9, x.size - 1))
        ax.add_collection(lc)
        ax.plot([], [], color="C0", label="response (dark -> light)")
        if kind == "standard":
            xs = np.linspace(-6.5, 6.5, 400)
            skel = [np.sign(v) * hy.skeleton(P, abs(v) * s.d_y)[0] / s.P_y for v in xs]
            ax.plot(xs, skel, "--", lw=0.8, color="0.5", label="skeleton")
            marks = (
                (5, "U- (-1 d_y)", (-5.5, 0.6)),
                (6, "U+ (2.5 d_y)", (2.6, -0.5)),
                (8, "U+' (2.0 d_y, nested)", (0.6, -1.0)),
            )
            for j, label, xy in marks:
                i = turn_idx[j]
                ax.plot(x[i], y[i], "o", ms=4, color="C3")
                ax.annotate(label, (x[i], y[i]), xy, fontsize=8, arrowprops={"arrowstyle": "->"})
        if kind == "bilinear":
            xs = np.linspace(-6.5, 6.5, 2)
            shift = 1 - s.K2 / s.K1
            for sign in (1, -1):
                ax.plot(xs, 0.1 * xs + sign * shift, "--", lw=0.8, color="0.5")
        ax.set_title(
            {
                "standard": "standard (degrading tri-linear)",
                "bilinear": "bilinear (K2 = K1/10, = Steel01 b=0.1)",
                "linear": "linear",
            }[kind]
        )
        ax.set_xlim(-7, 7)
        ax.set_xlabel("displacement d / d_y")
        ax.axhline(0, color="0.8", lw=0.6)
        ax.axvline(0, color="0.8", lw=0.6)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("restoring force f / P_y")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[2].set_ylim(-1.8, 1.8)
    fig.suptitle(
        "Displacement-controlled cyclic test, path 0 -> "
        + " -> ".join(f"{t:g}" for t in TURNS)
        + " d_y  (k_hy = 0.5, k_hmax = 0.6)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("hysteresis.png"))
