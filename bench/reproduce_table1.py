"""Reproduce the paper's Table 1 study end to end and write the figures of docs/reproduction.md.

Steps (each can be skipped):

1. run the bundled ``paper-table1`` study through the pipeline (``railquake study run``, local
   executor, ``--workers`` processes) into its own SQLite file, and record the wall time and
   cases per second (``--study-id N`` reuses a finished study in that file instead);
2. ``railquake study status / show --correlation --ratios`` into ``OUT/table1-*.txt`` and
   ``railquake study report ID --out OUT`` (the paper's Figs. 6 and 8);
3. ``railquake study export`` to a temporary directory, from which the numbers that
   docs/reproduction.md compares with the paper are computed and printed
   (``OUT/table1-summary.json``);
4. a Fig. 7-like time-history figure (w_s 18 kN/m, T_eq 0.5 s; (200 gal, 0.5 s), (200 gal, 1.3 s),
   (1000 gal, 0.5 s)) from ``solver.run_detailed(record=True)`` and ``run_simplified``
   (``OUT/fig7-time-histories.png``).

Usage::

    .venv/bin/python bench/reproduce_table1.py [--db /tmp/table1/table1.db] [--workers 2]
        [--out docs/reproduction] [--study-id N] [--no-fig7]

The design motions are cached in ``RAILQUAKE_CACHE_DIR`` (default: next to the database).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
RAILQUAKE = [str(REPO / ".venv" / "bin" / "railquake")]
if not Path(RAILQUAKE[0]).exists():
    RAILQUAKE = [sys.executable, "-m", "service.cli"]


def _env(db: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["RAILQUAKE_DATABASE_URL"] = f"sqlite:///{db}"
    env.setdefault("RAILQUAKE_CACHE_DIR", str(db.parent / "cache"))
    env["COLUMNS"] = "160"
    return env


def _cli(args: list[str], env: dict[str, str]) -> str:
    p = subprocess.run(RAILQUAKE + args, env=env, cwd=REPO, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"railquake {' '.join(args)} failed:\n{p.stdout}\n{p.stderr}")
    return p.stdout


def run_study(
    env: dict[str, str], workers: int, study_file: str = "paper-table1"
) -> tuple[int, float]:
    """Run the study file (Table 1 by default); return (study id, wall time s)."""
    t0 = time.perf_counter()
    out = _cli(["study", "run", study_file, "--workers", str(workers)], env)
    wall = time.perf_counter() - t0
    print(out)
    m = re.search(r"study (\d+)", out)
    if m is None:
        raise RuntimeError(f"no study id in the output of study run:\n{out}")
    return int(m.group(1)), wall


def _read(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def summary(csv_dir: Path) -> dict:
    """The numbers docs/reproduction.md compares with the paper, from the exported CSVs."""
    out: dict = {}
    _outcomes(csv_dir, out)
    _fig6a(csv_dir, out)
    _correlation(csv_dir, out)
    _fig8(csv_dir, out)
    return out


def _outcomes(csv_dir: Path, out: dict) -> None:
    """Cases by model and status; the detailed cases that did not end ok, by input."""
    cases = _read(csv_dir / "cases.csv")
    counts: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for c in cases:
        counts[c["model"]][c["status"]] += 1
    out["outcomes"] = {m: dict(v) for m, v in counts.items()}
    # unloaded detailed cases by amplitude / wave
    unl: dict[str, int] = defaultdict(int)
    for c in cases:
        if c["model"] == "detailed" and c["status"] != "ok":
            key = c["amplitude_gal"] + " gal" if c["wave"] == "sine" else c["wave"].split("/")[0]
            unl[f"{c['status']} {key}"] += 1
    out["detailed_not_ok_by_input"] = dict(unl)


def _fig6a(csv_dir: Path, out: dict) -> None:
    """Fig. 6a: detailed over simplified peak displacement in bands of the input period."""
    sp = _read(csv_dir / "spectra.csv")
    spec: dict[tuple, dict[float, float]] = defaultdict(dict)
    for r in sp:
        if r["max_disp_mm"] == "":
            continue
        key = (r["model"], float(r["T_eq_s"]), float(r["w_s_kN_m"]), float(r["amplitude_gal"]))
        spec[key][float(r["period_s"])] = float(r["max_disp_mm"])
    bands = {"T_in<1": (0.0, 0.999), "1<=T_in<=2": (0.999, 2.001), "T_in>2": (2.001, 99.0)}
    fig6a = []
    for (model, T_eq, w_s, a), d in sorted(spec.items()):
        if model != "detailed":
            continue
        s = spec[("simplified", T_eq, w_s, a)]
        row = {"T_eq": T_eq, "w_s": w_s, "amp": a}
        for name, (lo, hi) in bands.items():
            ps = [p for p in d if lo < p <= hi and p in s]
            rat = np.array([d[p] / s[p] for p in ps])
            if rat.size == 0:
                continue
            row[name] = {
                "median_det_over_simp": float(np.median(rat)),
                "share_det_below": float(np.mean(rat < 1.0)),
                "min": float(rat.min()),
                "max": float(rat.max()),
            }
        fig6a.append(row)
    out["fig6a_det_over_simp"] = fig6a


def _correlation(csv_dir: Path, out: dict) -> None:
    """Fig. 6b: the correlation grid."""
    corr = {}
    for r in _read(csv_dir / "correlation.csv"):
        corr[f"{float(r['amplitude_gal']):g}|{float(r['T_eq_s']):g}|{float(r['w_s_kN_m']):g}"] = (
            None if r["r"] == "" else float(r["r"])
        )
    out["correlation"] = corr


def _fig8(csv_dir: Path, out: dict) -> None:
    """Fig. 8: ratio bands over T_eq 0.5-1.5 s (the paper's range) and over all T_eq, and the
    mean ratio over the grounds of each structure."""
    rat: dict[str, list] = defaultdict(list)
    for r in _read(csv_dir / "ratios.csv"):
        if r["ratio"] == "":
            continue
        wave = r["wave"].removeprefix("design:")
        level, ground = wave.split("/")
        rat[level].append((ground, float(r["T_eq_s"]), float(r["w_s_kN_m"]), float(r["ratio"])))
    bands8 = {}
    for level, rows in rat.items():
        for tname, tsel in (("T_eq 0.5-1.5", lambda t: t <= 1.5), ("all T_eq", lambda t: True)):
            for wname, wsel in (
                ("w_s>=300", lambda w: w >= 300),
                ("w_s<=50", lambda w: w <= 50),
                ("w_s 100-250", lambda w: 100 <= w <= 250),
            ):
                v = np.array([x[3] for x in rows if tsel(x[1]) and wsel(x[2])])
                if v.size == 0:
                    continue
                bands8[f"{level} | {tname} | {wname}"] = {
                    "min": float(v.min()),
                    "p10": float(np.percentile(v, 10)),
                    "median": float(np.median(v)),
                    "p90": float(np.percentile(v, 90)),
                    "max": float(v.max()),
                    "n": int(v.size),
                    "share_above_1": float(np.mean(v > 1.0)),
                }
        # trend: mean ratio over grounds for each (T_eq, w_s)
        grid: dict[tuple, list] = defaultdict(list)
        for _g, T, w, x in rows:
            grid[(T, w)].append(x)
        out[f"ratio_mean_over_grounds {level}"] = {
            f"{T:g}|{w:g}": float(np.mean(v)) for (T, w), v in sorted(grid.items())
        }
    out["fig8_bands"] = bands8


def _lag(ph: dict[str, float], x: str, y: str) -> float:
    """Phase of x minus phase of y, degrees in [-180, 180)."""
    return float((np.degrees(ph[x] - ph[y]) + 180.0) % 360.0 - 180.0)


def rolling_check() -> dict:
    """Does the detailed > simplified band of light decks follow the car's rolling modes?

    w_s 18 kN/m, T_eq 0.5 s, 50 gal, 14 sine periods 0.3-4 s, detailed / simplified peak, with
    the air spring's lateral stiffness x0.5 / x1 / x2 (which moves the lower rolling modes).
    """
    from solver import Motion, Structure, Vehicle, run_detailed, run_simplified
    from solver.detailed import modes

    st = Structure(T_eq=0.5, w_s=18.0, k_hy=0.5, k_hmax=0.6)
    periods = np.geomspace(0.3, 4.0, 14)
    v0 = Vehicle.shinkansen()
    out = {}
    for scale in (0.5, 1.0, 2.0):
        v = v0.replace(air_spring_ky=v0.air_spring_ky * scale)
        f = np.sort(np.asarray(modes(v)[0]))[:2]
        ratios = []
        for T in periods:
            m = Motion.sine(float(T), 50.0)
            det = run_detailed(st, m, vehicle=v, keep_on_track=True)
            ratios.append(det.max_disp_m / run_simplified(st, m).max_disp_m)
        out[f"air_spring_ky x{scale:g}"] = {
            "lowest_modes_hz": [float(x) for x in f],
            "det_over_simp": {f"{T:.2f}": float(r) for T, r in zip(periods, ratios, strict=True)},
        }
    return out


def fig7(path: Path) -> dict:
    """Fig. 7-like time histories for the light deck; return the peak forces (kN)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from solver import Motion, Structure, run_detailed, run_simplified

    st = Structure(T_eq=0.5, w_s=18.0, k_hy=0.5, k_hmax=0.6)
    cases = [(200.0, 0.5), (200.0, 1.3), (1000.0, 0.5)]
    fig, axes = plt.subplots(5, 3, figsize=(15, 14), sharex="col")
    peaks = {}
    for j, (a, T_in) in enumerate(cases):
        m = Motion.sine(T_in, a)
        det = run_detailed(st, m, keep_on_track=True, record=True)
        simp = run_simplified(st, m, record=True)
        h, hs = det.history, simp.history
        t, ts = h["t"], hs["t"]
        tg = np.arange(m.acc.size) * m.dt
        ax = axes[0][j]
        ax.plot(ts, hs["disp"] * 1e3, "k", lw=0.9, label="simplified")
        ax.plot(t, h["disp"] * 1e3, "C3", lw=0.9, label="detailed")
        ax.set_ylabel("structure disp. (mm)")
        ax.set_title(f"({'abc'[j]}) {a:g} gal, T_eq 0.5 s, T_in {T_in:g} s")
        ax.legend(fontsize=8)
        ax = axes[1][j]
        ax.plot(t, h["rel_disp_carbody"] * 1e3, label="carbody")
        ax.plot(t, h["rel_disp_truck"] * 1e3, label="truck")
        ax.plot(t, h["rel_disp_wheelset"] * 1e3, label="wheelset")
        ax.set_ylabel("vehicle disp. rel. to rail (mm)")
        ax.legend(fontsize=8)
        ax = axes[2][j]
        ax.plot(tg, m.acc / 9.80665, color="0.6", lw=0.8, label="ground")
        ax.plot(t, h["acc_abs"] / 9.80665, "k", lw=0.8, label="structure")
        ax.plot(t, h["acc_carbody_abs"] / 9.80665, lw=0.8, label="carbody")
        ax.set_ylabel("abs. acceleration (g)")
        ax.legend(fontsize=8)
        ax = axes[3][j]
        ax.plot(t, h["acc_truck_abs"] / 9.80665, lw=0.6, label="truck")
        ax.plot(t, h["acc_wheelset_abs"] / 9.80665, lw=0.6, label="wheelset")
        ax.set_ylabel("abs. acceleration (g)")
        ax.legend(fontsize=8)
        ax = axes[4][j]
        ax.plot(t, h["flange_force"] / 1e3, "C3", lw=0.8, label="flange (wheelset 1)")
        ax.plot(t, h["creep_force_lateral"] / 1e3, "C0", lw=0.8, label="lateral creep, both wheels")
        # the paper's kinetic friction bound, 19.6 kN a wheel, for the wheelset's two wheels
        ax.axhline(2 * 19.6, color="0.5", ls=":", lw=0.8, label="2 x 19.6 kN")
        ax.axhline(-2 * 19.6, color="0.5", ls=":", lw=0.8)
        ax.set_ylabel("wheel-rail lateral force (kN)")
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=8)
        # phase of the carbody against the truck / wheelset at the input frequency (steady
        # part, cycles 2-9), degrees; negative = the carbody lags
        sel = (t > 2 * T_in) & (t < 9 * T_in)
        rot = np.exp(-2j * np.pi * t[sel] / T_in)
        ph = {k: np.angle(np.sum(h[k][sel] * rot)) for k in ("rel_disp_carbody", "rel_disp_truck")}
        ph["rel_disp_wheelset"] = np.angle(np.sum(h["rel_disp_wheelset"][sel] * rot))

        peaks[f"{a:g} gal, T_in {T_in:g} s"] = {
            "phase_carbody_minus_truck_deg": _lag(ph, "rel_disp_carbody", "rel_disp_truck"),
            "phase_carbody_minus_wheelset_deg": _lag(ph, "rel_disp_carbody", "rel_disp_wheelset"),
            "status": det.status,
            "det_max_disp_mm": det.max_disp_m * 1e3,
            "simp_max_disp_mm": simp.max_disp_m * 1e3,
            "max_flange_kN": det.max_flange_force_N / 1e3,
            "max_creep_kN": det.max_creep_force_N / 1e3,
            "max_lateral_creep_wheelset1_kN": float(np.abs(h["creep_force_lateral"]).max() / 1e3),
            "max_rel_carbody_mm": det.max_rel_disp_carbody_m * 1e3,
            "max_rel_truck_mm": det.max_rel_disp_truck_m * 1e3,
            "max_rel_wheelset_mm": det.max_rel_disp_wheelset_m * 1e3,
            "min_wheel_load_ratio": det.min_wheel_load_ratio,
        }
    fig.suptitle("Fig. 7-like time histories, w_s = 18 kN/m, T_eq = 0.5 s (car kept on track)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return peaks


def main() -> None:
    """Run / report Table 1 and write the reproduction figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", type=Path, default=Path("/tmp/table1/table1.db"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "reproduction")
    ap.add_argument("--study-id", type=int, default=None, help="reuse this finished study")
    ap.add_argument("--no-fig7", action="store_true")
    ap.add_argument(
        "--study-file",
        default="paper-table1",
        help="another study file or bundled example, e.g. quick to check this script quickly",
    )
    args = ap.parse_args()
    args.db.parent.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    env = _env(args.db.resolve())
    os.environ.update({k: env[k] for k in ("RAILQUAKE_DATABASE_URL", "RAILQUAKE_CACHE_DIR")})
    timing = {}
    if args.study_id is None:
        sid, wall = run_study(env, args.workers, args.study_file)
        timing = {"wall_s": wall, "workers": args.workers}
    else:
        sid = args.study_id
    status = _cli(["study", "status", str(sid)], env)
    print(status)
    (args.out / "table1-status.txt").write_text(status)
    tables = _cli(["study", "show", str(sid), "--correlation", "--ratios"], env)
    (args.out / "table1-correlation-ratios.txt").write_text(tables)
    print(_cli(["study", "report", str(sid), "--out", str(args.out)], env))
    with tempfile.TemporaryDirectory() as tmp:
        _cli(["study", "export", str(sid), "--csv", tmp], env)
        res = summary(Path(tmp))
    if timing:
        n = sum(sum(v.values()) for v in res["outcomes"].values())
        timing["cases"] = n
        timing["cases_per_s"] = n / timing["wall_s"]
        res["timing"] = timing
        print(f"wall {timing['wall_s']:.0f} s, {n} cases, {timing['cases_per_s']:.1f} cases/s")
    if not args.no_fig7:
        res["fig7"] = fig7(args.out / "fig7-time-histories.png")
        res["rolling_check"] = rolling_check()
    (args.out / "table1-summary.json").write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items() if k != "fig6a_det_over_simp"}, indent=1))


if __name__ == "__main__":
    main()
