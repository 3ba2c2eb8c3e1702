"""Sensitivity of the paper's headline metrics to the detailed model's estimated parameters.

One estimated parameter at a time over its range (docs/architecture.md §4.3,
docs/calibration.md), all
others at the calibrated defaults, on a reduced Table 1 grid:

- structures: T_eq 0.5 / 1.0 s x w_s 18 / 350 kN/m (k_hy 0.5, k_hmax 0.6, standard hysteresis);
- sines: 16 periods geometrically spaced over 0.2-8.0 s at 50 / 200 / 1000 gal (the paper's
  shape: 10 cycles, 1-cycle cosine ramps, 5 s free vibration);
- design motions: L1, L2-I, L2-II on G1 and G3;
- the car kept on the track (``keep_on_track=True``, the paper's assumption, DESIGN §4.7).

Parameters: rail tilting spring 1e7-5e7 N/m; lateral stopper stiffness x0.5 / x4; carbody CG
height 1.25-1.45 m; Kalker creep coefficients f11, f22 x0.5 / x2; k_hmax 0.55-0.7 (the only
one that also changes the simplified model).

Headline metrics per variant: the correlation coefficient (Pearson, over the 16 periods) of
the detailed and simplified displacement spectra for the light (18 kN/m) and the heavy
(350 kN/m) deck at each amplitude, averaged over the two T_eq; and the displacement ratio
simplified / detailed for each design level, averaged over T_eq and the two grounds.

Run (after any other heavy job; ≈ 3,000 detailed analyses, a few minutes on 2 cores)::

    .venv/bin/python bench/sensitivity.py [--workers 2] [--out docs/reproduction]

It prints a Markdown table (also written to ``OUT/sensitivity.md``), writes the raw metrics to
``OUT/sensitivity.json`` and the figure ``OUT/sensitivity.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path

import numpy as np

T_EQS = (0.5, 1.0)  # s
W_SS = (18.0, 350.0)  # kN/m
AMPS = (50.0, 200.0, 1000.0)  # gal
PERIODS = tuple(float(p) for p in np.geomspace(0.2, 8.0, 16))  # s
LEVELS = ("L1", "L2-I", "L2-II")
GROUNDS = ("G1", "G3")
K_HY = 0.5
K_HMAX = 0.6

# (parameter label, Vehicle field or "k_hmax" / "creep", default, values to try)
PARAMETERS: tuple[tuple[str, str, float, tuple[float, ...]], ...] = (
    ("rail tilting spring (N/m)", "rail_tilt_k", 5e7, (1e7, 2e7, 5e7)),
    ("lateral stopper stiffness (N/m)", "lateral_stopper_k", 5e6, (2.5e6, 5e6, 2e7)),
    ("carbody CG height (m)", "carbody_cg_height", 1.40, (1.25, 1.35, 1.40, 1.45)),
    ("Kalker f11, f22 (x default)", "creep", 1.0, (0.5, 1.0, 2.0)),
    ("k_hmax (-)", "k_hmax", K_HMAX, (0.55, 0.6, 0.7)),
)


def _variants() -> list[tuple[str, str, float]]:
    """(label, field, value): the baseline first, then each non-default value."""
    out = [("baseline", "", 0.0)]
    for label, field, default, values in PARAMETERS:
        for v in values:
            if not np.isclose(v, default):
                out.append((label, field, v))
    return out


@lru_cache(maxsize=128)
def _motion(key: str):  # type: ignore[no-untyped-def]
    from solver import Motion, design_motions

    if key.startswith("sine:"):
        _, amp, period = key.split(":")
        return Motion.sine(
            float(period), float(amp), cycles=10, ramp_cycles=1.0, free_vibration=5.0
        )
    return design_motions.get(key)


def _vehicle(field: str, value: float):  # type: ignore[no-untyped-def]
    from solver import Vehicle

    v = Vehicle.shinkansen()
    if field in ("", "k_hmax"):
        return v
    if field == "creep":
        return v.replace(kalker_f11=v.kalker_f11 * value, kalker_f22=v.kalker_f22 * value)
    return v.replace(**{field: value})


def _run(task: tuple[str, str, float, float, float, str]) -> tuple:
    """One case: (model, field, value, T_eq, w_s, motion key) -> (task, peak m, status)."""
    from solver import Structure, run_detailed, run_simplified

    model, field, value, T_eq, w_s, key = task
    k_hmax = value if field == "k_hmax" else K_HMAX
    st = Structure(T_eq=T_eq, w_s=w_s, k_hy=K_HY, k_hmax=k_hmax)
    m = _motion(key)
    if model == "simplified":
        r = run_simplified(st, m)
    else:
        r = run_detailed(st, m, vehicle=_vehicle(field, value), keep_on_track=True)
    return task, float(r.max_disp_m), str(r.status)


def _keys() -> list[str]:
    sines = [f"sine:{a:g}:{p!r}" for a in AMPS for p in PERIODS]
    design = [f"{lv}/{g}" for lv in LEVELS for g in GROUNDS]
    return sines + design


def build_tasks() -> list[tuple[str, str, float, float, float, str]]:
    """All cases: detailed for every variant, simplified for baseline and each k_hmax value."""
    tasks = []
    keys = _keys()
    for _label, field, value in _variants():
        models = ["detailed"] + (["simplified"] if field in ("", "k_hmax") else [])
        for model in models:
            for T_eq in T_EQS:
                for w_s in W_SS:
                    for key in keys:
                        tasks.append((model, field, value, T_eq, w_s, key))
    # longest first: better load balance
    tasks.sort(key=lambda t: -_cost(t[5]))
    return tasks


def _cost(key: str) -> float:
    if key.startswith("sine:"):
        return 10 * float(key.split(":")[2]) + 5
    return 60.0


def metrics(peaks: dict[tuple, float]) -> dict[str, dict[str, float]]:
    """Headline correlations and ratios for each variant (keyed by 'label=value')."""
    from solver.metrics import correlation

    out: dict[str, dict[str, float]] = {}
    for _label, field, value in _variants():
        simp_field, simp_value = (field, value) if field == "k_hmax" else ("", 0.0)
        row: dict[str, float] = {}
        for w_s in W_SS:
            for a in AMPS:
                cs = []
                for T_eq in T_EQS:
                    det = [
                        peaks[("detailed", field, value, T_eq, w_s, f"sine:{a:g}:{p!r}")]
                        for p in PERIODS
                    ]
                    sim = [
                        peaks[
                            ("simplified", simp_field, simp_value, T_eq, w_s, f"sine:{a:g}:{p!r}")
                        ]
                        for p in PERIODS
                    ]
                    cs.append(correlation(det, sim))
                row[f"corr w{w_s:g} {a:g}gal"] = float(np.mean(cs))
            for lv in LEVELS:
                rs = []
                for T_eq in T_EQS:
                    for g in GROUNDS:
                        key = f"{lv}/{g}"
                        d = peaks[("detailed", field, value, T_eq, w_s, key)]
                        s = peaks[("simplified", simp_field, simp_value, T_eq, w_s, key)]
                        rs.append(s / d)
                row[f"ratio w{w_s:g} {lv}"] = float(np.mean(rs))
        name = "baseline" if not field else f"{field}={value:g}"
        out[name] = row
    return out


COLUMNS = (
    "corr w18 50gal",
    "corr w18 200gal",
    "corr w18 1000gal",
    "corr w350 50gal",
    "corr w350 1000gal",
    "ratio w18 L1",
    "ratio w350 L1",
    "ratio w18 L2-I",
    "ratio w350 L2-I",
    "ratio w18 L2-II",
    "ratio w350 L2-II",
)


def table(res: dict[str, dict[str, float]]) -> str:
    """Markdown table of the headline metrics, one row per variant."""
    head = "| variant | " + " | ".join(COLUMNS) + " |"
    sep = "|---|" + "---|" * len(COLUMNS)
    rows = [head, sep]
    for name, row in res.items():
        rows.append(f"| {name} | " + " | ".join(f"{row[c]:.3f}" for c in COLUMNS) + " |")
    return "\n".join(rows)


def figure(res: dict[str, dict[str, float]], path: Path) -> None:
    """Two rows of panels (correlations, ratios), one column per parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = res["baseline"]
    fig, axes = plt.subplots(
        2, len(PARAMETERS), figsize=(4.0 * len(PARAMETERS), 7.5), squeeze=False
    )
    corr_cols = [c for c in COLUMNS if c.startswith("corr")]
    ratio_cols = [c for c in COLUMNS if c.startswith("ratio")]
    for j, (label, field, default, values) in enumerate(PARAMETERS):
        xs = list(values)
        for i, cols in enumerate((corr_cols, ratio_cols)):
            ax = axes[i][j]
            for c in cols:
                ys = [base[c] if np.isclose(v, default) else res[f"{field}={v:g}"][c] for v in xs]
                ls = "-" if "w18" in c else "--"
                ax.plot(xs, ys, ls, marker="o", label=c)
            ax.axvline(default, color="0.7", lw=0.8)
            if field in ("rail_tilt_k", "lateral_stopper_k"):
                ax.set_xscale("log")
            ax.set_xlabel(label)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(
                    "correlation (16 periods)" if i == 0 else "ratio simplified / detailed"
                )
            if i == 1:
                ax.axhline(1.0, color="k", lw=0.6)
    axes[0][-1].legend(fontsize=7, loc="best")
    axes[1][-1].legend(fontsize=7, loc="best")
    fig.suptitle(
        "Sensitivity of the headline metrics (T_eq 0.5/1.0 s, w_s 18 (solid) / 350 (dashed) kN/m; "
        "ratios: mean over G1, G3); grey line = default"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    """Run the sweep, print the table, write JSON, Markdown and the figure."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("docs/reproduction"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    tasks = build_tasks()
    print(
        f"{len(tasks)} analyses, {len(_variants())} variants, {args.workers} processes", flush=True
    )
    t0 = time.perf_counter()
    peaks: dict[tuple, float] = {}
    statuses: dict[str, int] = {}
    with ProcessPoolExecutor(max_workers=args.workers) as ex:
        for task, peak, status in ex.map(_run, tasks, chunksize=8):
            peaks[task] = peak
            statuses[status] = statuses.get(status, 0) + 1
    wall = time.perf_counter() - t0
    res = metrics(peaks)
    md = table(res)
    print(md)
    print(f"outcomes: {statuses}; wall {wall:.0f} s ({len(tasks) / wall:.1f} analyses/s)")
    (args.out / "sensitivity.md").write_text(md + "\n")
    (args.out / "sensitivity.json").write_text(
        json.dumps(
            {"metrics": res, "outcomes": statuses, "wall_s": wall, "cpu": os.cpu_count()}, indent=1
        )
    )
    figure(res, args.out / "sensitivity.png")
    print(f"wrote {args.out / 'sensitivity.png'}")


if __name__ == "__main__":
    main()
