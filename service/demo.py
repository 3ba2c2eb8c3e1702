"""`make demo`: a real reduced study on this machine, with no servers.

Until the study pipeline lands this runs the simplified model over the paper's sine suite for a
few (T_eq, w_s) and prints the displacement response spectra as a table (mm).
"""

from __future__ import annotations

import time

import numpy as np
from rich.console import Console
from rich.table import Table

import solver


def main() -> None:
    """Run the demo and print its tables."""
    console = Console()
    periods = np.geomspace(0.2, 8.0, 12)
    structures = [solver.Structure(T, w) for T in (0.5, 1.0) for w in (18.0, 350.0)]
    t0 = time.perf_counter()
    for amp in (50.0, 200.0, 1000.0):
        motions = solver.sine_suite(periods, amplitudes_gal=(amp,))
        table = Table(title=f"Simplified model: peak structure displacement (mm), sine {amp:g} gal")
        table.add_column("T_in (s)", justify="right")
        for s in structures:
            table.add_column(f"T_eq {s.T_eq:g} s\nw_s {s.w_s:g} kN/m", justify="right")
        spectra = [solver.metrics.response_spectrum(s, motions) for s in structures]
        for i, p in enumerate(periods):
            table.add_row(f"{p:.2f}", *(f"{sp.max_disp_mm[i]:.1f}" for sp in spectra))
        console.print(table)
    console.print(
        f"{len(structures) * 3 * len(periods)} analyses in {time.perf_counter() - t0:.1f} s"
    )


if __name__ == "__main__":
    main()
