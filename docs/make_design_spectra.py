"""Write solver/data/design_spectra.csv: the 5 %-damped target spectra of the design suite.

Run ``.venv/bin/python docs/make_design_spectra.py`` to regenerate the file. Every rule used
here is described in docs/motions.md ("Target spectra"); the CSV's provenance column repeats it
row by row.

Source values (docs/architecture.md §5, the 5 %-damped spectra of RTRI's standard waves) exist
for L2-I and
L2-II on G1 and G3 at T = 0.1 ... 3.0 s, with their PGAs. Everything else is an estimate:

* PGA row: Sa at T = 0.02 s is taken as the PGA (a 50 Hz oscillator follows the ground).
* T = 4 and 5 s: power-law extrapolation of the 2-3 s slope.
* G0 = 0.75 x G1 (docs/architecture.md §5).
* G2 = geometric mean of G1 and G3 (plateau 0.3-0.7 s, between the two).
* G4-G7: G3 shifted to longer periods by s and scaled by s^-0.75:
  Sa_Gx(T) = s^-0.75 Sa_G3(T / s), s = 1.4 / 2.0 / 2.6 / 3.2, so the peak moves from 0.5 s
  (G3) to 0.7 / 1.0 / 1.3 / 1.6 s and the peak spectral velocity grows as s^0.25.
* L1 = 0.30 x L2-I on every ground class (PGA 157-200 gal on G1-G3, "of the order of 200 gal").
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "solver" / "data" / "design_spectra.csv"

GIVEN_T = (0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0)
GIVEN = {
    ("L2-II", "G1"): ((2052, 2197, 2160, 2341, 1644, 1060, 667, 486, 270), 944),
    ("L2-II", "G3"): ((1029, 1575, 2106, 2507, 2454, 1914, 1186, 848, 489), 872),
    ("L2-I", "G1"): ((1473, 1528, 1534, 1500, 1358, 968, 649, 465, 273), 524),
    ("L2-I", "G3"): ((1058, 1594, 2151, 2333, 2212, 1764, 1161, 831, 501), 664),
}
PGA_T = 0.02
EXTRA_T = (4.0, 5.0)
PERIODS = (PGA_T, *GIVEN_T, *EXTRA_T)
SHIFT = {"G4": 1.4, "G5": 2.0, "G6": 2.6, "G7": 3.2}
SHIFT_EXPONENT = -0.75
G0_FACTOR = 0.75
L1_FACTOR = 0.30
SRC = "RTRI standard wave"


def _given_curve(level: str, ground: str) -> tuple[np.ndarray, list[str]]:
    sa, pga = GIVEN[(level, ground)]
    t23 = np.log(sa[-1] / sa[-2]) / np.log(GIVEN_T[-1] / GIVEN_T[-2])
    ext = [sa[-1] * (t / GIVEN_T[-1]) ** t23 for t in EXTRA_T]
    values = np.array([pga, *sa, *ext], dtype=float)
    prov = [f"{SRC} (PGA {pga} gal, taken as Sa at {PGA_T} s)"]
    prov += [SRC] * len(GIVEN_T)
    prov += [f"estimate: power-law extrapolation of the {SRC} 2-3 s slope (T^{t23:.2f})"] * 2
    return values, prov


def _loglog(t: np.ndarray, periods: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Log-log interpolation, constant beyond both ends."""
    return np.exp(np.interp(np.log(t), np.log(periods), np.log(values)))


def targets() -> list[tuple[str, str, float, float, str]]:
    """All rows (level, ground, period_s, sa_gal, provenance)."""
    p = np.array(PERIODS)
    rows: list[tuple[str, str, float, float, str]] = []
    l2: dict[tuple[str, str], tuple[np.ndarray, list[str]]] = {}
    for level in ("L2-I", "L2-II"):
        g1, p1 = _given_curve(level, "G1")
        g3, p3 = _given_curve(level, "G3")
        l2[(level, "G0")] = (G0_FACTOR * g1, [f"estimate: {G0_FACTOR} x {level}/G1"] * p.size)
        l2[(level, "G1")] = (g1, p1)
        l2[(level, "G2")] = (
            np.sqrt(g1 * g3),
            [f"estimate: geometric mean of {level}/G1 and {level}/G3"] * p.size,
        )
        l2[(level, "G3")] = (g3, p3)
        for ground, s in SHIFT.items():
            a = s**SHIFT_EXPONENT
            l2[(level, ground)] = (
                a * _loglog(p / s, p, g3),
                [f"estimate: {a:.3f} x {level}/G3 at T/{s} (period shift {s}, scale s^-0.75)"]
                * p.size,
            )
    for ground in [f"G{i}" for i in range(8)]:
        sa, _ = l2[("L2-I", ground)]
        prov = [f"estimate: {L1_FACTOR} x L2-I/{ground}"] * p.size
        for t, v, pr in zip(p, L1_FACTOR * sa, prov, strict=True):
            rows.append(("L1", ground, float(t), float(v), pr))
    for level in ("L2-I", "L2-II"):
        for ground in [f"G{i}" for i in range(8)]:
            sa, prov = l2[(level, ground)]
            for t, v, pr in zip(p, sa, prov, strict=True):
                rows.append((level, ground, float(t), float(v), pr))
    return rows


def main() -> None:
    """Write the CSV."""
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with OUT.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["level", "ground", "period_s", "sa_gal", "provenance"])
        for level, ground, t, v, pr in targets():
            w.writerow([level, ground, f"{t:g}", f"{v:.1f}", pr])
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
