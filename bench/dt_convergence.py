"""dt-convergence study of the detailed model (docs/dt-convergence.md).

Usage: ``.venv/bin/python bench/dt_convergence.py``. For each case, runs dt = 2e-3, 1e-3
(the default), 5e-4 and 2.5e-4 s and prints the peak structure displacement and the peak
flange force with the relative change of each step against the next finer one (markdown).
"""

from __future__ import annotations

from solver import Motion, Structure, run_detailed

CASES = [
    ("w_s 18, T_eq 0.5, 50 gal, T_in 1.0", Structure(T_eq=0.5, w_s=18.0), Motion.sine(1.0, 50.0)),
    ("w_s 18, T_eq 0.5, 200 gal, T_in 0.5", Structure(T_eq=0.5, w_s=18.0), Motion.sine(0.5, 200.0)),
    ("w_s 18, T_eq 0.5, 200 gal, T_in 1.3", Structure(T_eq=0.5, w_s=18.0), Motion.sine(1.3, 200.0)),
    (
        "w_s 18, T_eq 0.5, 1000 gal, T_in 0.5",
        Structure(T_eq=0.5, w_s=18.0),
        Motion.sine(0.5, 1000.0),
    ),
    (
        "w_s 350, T_eq 1.0, 200 gal, T_in 1.0",
        Structure(T_eq=1.0, w_s=350.0),
        Motion.sine(1.0, 200.0),
    ),
    ("w_s 50, T_eq 1.5, 200 gal, T_in 2.0", Structure(T_eq=1.5, w_s=50.0), Motion.sine(2.0, 200.0)),
]
DTS = (2e-3, 1e-3, 5e-4, 2.5e-4)


def main() -> None:
    print(
        "| case | dt (s) | peak disp (mm) | change vs dt/2 | peak flange (kN) | change vs dt/2 "
        "| status |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, st, m in CASES:
        rs = [run_detailed(st, m, dt=dt) for dt in DTS]
        for i, (dt, r) in enumerate(zip(DTS, rs, strict=True)):
            if i + 1 < len(rs):
                f = rs[i + 1]
                du = f"{(r.max_disp_m / f.max_disp_m - 1) * 100:+.3f} %"
                dfl = (
                    f"{(r.max_flange_force_N / f.max_flange_force_N - 1) * 100:+.3f} %"
                    if f.max_flange_force_N > 0
                    else "(no contact)"
                )
            else:
                du = dfl = "(reference)"
            print(
                f"| {name} | {dt:g} | {r.max_disp_m * 1e3:.3f} | {du} | "
                f"{r.max_flange_force_N / 1e3:.2f} | {dfl} | {r.status} |"
            )


if __name__ == "__main__":
    main()
