"""Sensitivity of the detailed model's validation targets to the estimated vehicle parameters.

Usage: ``.venv/bin/python bench/calibration_sweep.py`` (docs/calibration.md). For the default
vehicle and one-at-a-time changes of the estimated parameters, prints (markdown): the pushover
coefficients (wheel load zero, lateral and vertical stopper contact) and, for w_s = 18 kN/m,
T_eq = 0.5 s, the peak flange and creep forces at (200 gal, 0.5 s), (200 gal, 1.3 s) and
(1000 gal, 0.5 s).
"""

from __future__ import annotations

from solver import Motion, Structure, Vehicle, pushover, run_detailed

V0 = Vehicle.shinkansen()
VARIANTS = [
    ("default", {}),
    ("carbody_cg_height 1.25", {"carbody_cg_height": 1.25}),
    ("carbody_cg_height 1.35", {"carbody_cg_height": 1.35}),
    ("carbody_cg_height 1.45", {"carbody_cg_height": 1.45}),
    ("lateral_stopper_gap 25 mm", {"lateral_stopper_gap": 0.025}),
    ("lateral_stopper_gap 30 mm", {"lateral_stopper_gap": 0.030}),
    ("rail_tilt_k 1e7", {"rail_tilt_k": 1e7}),
    ("rail_tilt_k 2e7", {"rail_tilt_k": 2e7}),
    ("rail_tilt_k 3e7", {"rail_tilt_k": 3e7}),
    ("lateral_stopper_k 1e7", {"lateral_stopper_k": 1e7}),
    ("kalker f11, f22 x 0.5", {"kalker_f11": 5e6, "kalker_f22": 4.5e6}),
    ("yaw_damper_c 3e5", {"yaw_damper_c": 3e5}),
    ("yaw_damper_c 2e6", {"yaw_damper_c": 2e6}),
    ("stopper/damper height 0.8 m", {"lateral_stopper_height": 0.8, "lateral_damper_height": 0.8}),
    (
        "old defaults (CG 1.35, gap 25 mm, k_r 2e7)",
        {"carbody_cg_height": 1.35, "lateral_stopper_gap": 0.025, "rail_tilt_k": 2e7},
    ),
]
CASES = ((200.0, 0.5), (200.0, 1.3), (1000.0, 0.5))


def main() -> None:
    st = Structure(T_eq=0.5, w_s=18.0)
    motions = {c: Motion.sine(c[1], c[0]) for c in CASES}
    head = " | ".join(f"flange / creep {a:g} gal {T:g} s (kN)" for a, T in CASES)
    print(f"| variant | k wheel load 0 | k lat. stopper | k vert. stopper | {head} |")
    print("|---" * (4 + len(CASES)) + "|")
    for name, kw in VARIANTS:
        v = V0.replace(**kw)
        p = pushover(v)
        cells = []
        for c in CASES:
            r = run_detailed(st, motions[c], vehicle=v)
            flag = "" if r.status == "ok" else f" ({r.status})"
            cells.append(
                f"{r.max_flange_force_N / 1e3:.1f} / {r.max_creep_force_N / 1e3:.1f}{flag}"
            )
        print(
            f"| {name} | {p.k_unload:.3f} | {p.k_lateral_stopper:.3f} | "
            f"{p.k_vertical_stopper:.3f} | " + " | ".join(cells) + " |",
            flush=True,
        )


if __name__ == "__main__":
    main()
