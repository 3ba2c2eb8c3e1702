"""Generate docs/pushover.png and docs/cyclic.png (the paper's Fig. 5) from the detailed model.

Usage: ``.venv/bin/python bench/detailed_figures.py`` (prints the key coefficients).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from solver import cyclic, pushover  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _panel(ax, c, title):
    ax.plot(c.rel_disp_carbody * 1e3, c.coefficient, label="carbody", lw=1)
    ax.plot(c.rel_disp_truck * 1e3, c.coefficient, label="truck (front)", lw=1)
    ax.plot(c.rel_disp_wheelset * 1e3, c.coefficient, label="wheelset (1st)", lw=1)
    ax.set_xlabel("lateral displacement relative to the rail (mm)")
    ax.set_ylabel("seismic coefficient (carbody acc / g)")
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)


def main() -> None:
    p = pushover()
    print(
        f"pushover: wheel load zero at k = {p.k_unload:.3f}; lateral stopper at "
        f"k = {p.k_lateral_stopper:.3f}; vertical stopper at k = {p.k_vertical_stopper:.3f}"
    )
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    _panel(ax, p, f"Pushover (rate 0.01 g/s): wheel load zero at k = {p.k_unload:.3f}")
    for k, lab in (
        (p.k_lateral_stopper, "lateral stopper"),
        (p.k_vertical_stopper, "vertical stopper"),
    ):
        ax.axhline(k, color="grey", ls=":", lw=0.8)
        ax.text(ax.get_xlim()[1] * 0.98, k, lab, ha="right", va="bottom", fontsize=7)
    ax.axhline(p.k_unload, color="red", ls="--", lw=0.8)
    fig.tight_layout()
    fig.savefig(DOCS / "pushover.png", dpi=110)
    c = cyclic()
    print(
        f"cyclic: wheel load zero at k = {c.k_unload_pos:.3f} (+) / {c.k_unload_neg:.3f} (-); "
        f"first at {c.k_unload:.3f}"
    )
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.5))
    _panel(
        axs[0],
        c,
        f"Cyclic (T = 20 s, keep on track): unloading at k = "
        f"+{c.k_unload_pos:.3f} / -{c.k_unload_neg:.3f}",
    )
    axs[0].plot(p.rel_disp_carbody * 1e3, p.coefficient, "k--", lw=0.8, label="pushover carbody")
    axs[0].plot(-p.rel_disp_carbody * 1e3, -p.coefficient, "k--", lw=0.8)
    axs[0].legend(fontsize=8)
    axs[1].plot(c.rel_disp_wheelset * 1e3, c.coefficient, lw=0.8, color="C2")
    axs[1].axvline(5, color="grey", ls=":")
    axs[1].axvline(-5, color="grey", ls=":")
    axs[1].set_xlabel("wheelset lateral displacement relative to the rail (mm)")
    axs[1].set_ylabel("seismic coefficient")
    axs[1].set_title("wheelset: friction (creep) loop inside the 5 mm flange gap", fontsize=9)
    axs[1].grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(DOCS / "cyclic.png", dpi=110)


if __name__ == "__main__":
    main()
