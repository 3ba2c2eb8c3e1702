"""The design-motion suite (solver.design_motions): targets, matching, durations, cache, API."""

from __future__ import annotations

import csv
import time
from importlib import resources

import numpy as np
import pytest

import solver
from solver import design_motions as dm
from solver.spectrum import elastic
from solver.units import GAL

#: the acceptance grid: 1500 periods over 0.1-3 s plus the tabulated target periods
PERIODS = np.union1d(np.geomspace(0.1, 3.0, 1500), [0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0])
DURATION = {"L1": (15.0, 30.0), "L2-I": (35.0, 41.0), "L2-II": (8.0, 14.0)}


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    """All 24 motions, generated once into a fresh cache directory (timed)."""
    cache = tmp_path_factory.mktemp("cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("RAILQUAKE_CACHE_DIR", str(cache))
    dm.generate("L2-II/G1")  # compile the numba kernels outside the timing
    dm._MEMO.clear()  # other tests may have loaded motions in this process
    # CPU time of this process: the machine is shared, wall time depends on the neighbours
    t0 = time.process_time()
    motions = solver.design_suite()
    elapsed = time.process_time() - t0
    yield motions, elapsed, cache
    mp.undo()


def test_data_file_columns_and_provenance():
    text = resources.files("solver").joinpath("data/design_spectra.csv").read_text()
    rows = list(csv.DictReader(text.splitlines()))
    assert list(rows[0]) == ["level", "ground", "period_s", "sa_gal", "provenance"]
    keys = {(r["level"], r["ground"]) for r in rows}
    assert len(keys) == 24
    given = {
        ("L2-II", "G1", "0.5"): 2341.0,
        ("L2-II", "G3", "0.7"): 2454.0,
        ("L2-I", "G1", "3"): 273.0,
        ("L2-I", "G3", "0.1"): 1058.0,
    }
    for r in rows:
        k = (r["level"], r["ground"], r["period_s"])
        if k in given:
            assert float(r["sa_gal"]) == given[k]
            assert r["provenance"] == "RTRI standard wave"
        if r["level"] == "L1" or r["ground"] in ("G0", "G2", "G4", "G5", "G6", "G7"):
            assert r["provenance"].startswith("estimate: ")
    # G0 = 0.75 G1 (docs/architecture.md §5); the peak moves to longer periods from G3 to G7
    g0, g1 = dm.target("L2-II/G0"), dm.target("L2-II/G1")
    np.testing.assert_allclose(g0.sa_gal, 0.75 * g1.sa_gal, rtol=1e-3)
    peaks = [
        dm.target(f"L2-I/G{i}").periods[np.argmax(dm.target(f"L2-I/G{i}").sa_gal)]
        for i in (3, 4, 5, 6, 7)
    ]
    assert peaks == sorted(peaks) and peaks[-1] > peaks[0]
    assert 1.0 <= dm.target("L2-II/G5").periods[np.argmax(dm.target("L2-II/G5").sa_gal)] <= 1.5
    assert 150 <= dm.target("L1/G3").pga_gal <= 250


def test_suite_names_and_generation_time(suite):
    motions, elapsed, _ = suite
    assert tuple(motions) == dm.NAMES and len(motions) == 24
    assert elapsed < 10.0, f"generating the 24 motions took {elapsed:.1f} s of CPU"
    m = motions["L2-I/G3"]
    assert m.name == "L2-I/G3" and m.dt == dm.DT
    assert m.meta["level"] == "L2-I" and m.meta["ground"] == "G3"
    assert m.meta["provenance"] == "RTRI standard wave"
    assert motions["L1/G3"].meta["provenance"].startswith("estimate:")


def test_spectra_within_15_percent(suite):
    motions, _, _ = suite
    worst = {}
    for name, m in motions.items():
        sa = elastic(m.acc, m.dt, PERIODS, 0.05).sa / GAL
        worst[name] = float(np.max(np.abs(sa / dm.target(name).at(PERIODS) - 1)))
        assert m.meta["max_misfit"] == pytest.approx(worst[name], abs=0.01)
    bad = {k: round(v, 3) for k, v in worst.items() if v > 0.15}
    assert not bad, f"spectral misfit above 15 %: {bad}"


def test_durations_pga_and_baseline(suite):
    motions, _, _ = suite
    for name, m in motions.items():
        lo, hi = DURATION[m.meta["level"]]
        d = dm.d5_95(m.acc, m.dt)
        assert lo <= d <= hi, f"{name}: 5-95 % duration {d:.1f} s outside {lo}-{hi} s"
        assert m.meta["d5_95_s"] == pytest.approx(d)
        assert m.meta["pga_gal"] == pytest.approx(m.pga_gal)
        assert 0.6 <= m.pga_gal / m.meta["target_pga_gal"] <= 1.6, name
        v, u = dm.integrate(m.acc, m.dt)
        assert abs(v[-1]) < 1e-9 and abs(u[-1]) < 1e-9, name  # final velocity/displacement zero
        # no drift: the displacement oscillates about zero (the mean over the last 20 % of the
        # record, where long-period waves still ring, is small against the peak)
        tail = u[int(0.8 * u.size) :]
        assert abs(np.mean(tail)) < 0.1 * np.max(np.abs(u)), name
        assert abs(np.mean(u)) < 0.2 * np.max(np.abs(u)), name
    # L2-I long, L2-II short, L1 in between, on every ground class
    for g in dm.GROUNDS:
        d = [dm.d5_95(motions[f"{lv}/{g}"].acc, dm.DT) for lv in ("L2-II", "L1", "L2-I")]
        assert d == sorted(d)


def test_deterministic_and_cached(suite, monkeypatch):
    motions, _, cache = suite
    monkeypatch.setenv("RAILQUAKE_CACHE_DIR", str(cache))
    files = sorted((cache / "design").glob("*.npz"))
    assert len(files) == 24
    dm._MEMO.clear()  # force a read from the disk cache
    t0 = time.perf_counter()
    again = dm.get("L2-II/G3")
    assert time.perf_counter() - t0 < 0.5
    np.testing.assert_array_equal(again.acc, motions["L2-II/G3"].acc)
    # regenerated from scratch (no cache) it is the same motion, sample for sample
    fresh, _ = dm.generate("L2-II/G3")
    np.testing.assert_allclose(fresh, again.acc, rtol=0, atol=1e-12)
    # a corrupt cache file is regenerated, not an error
    path = dm._cache_path("L2-II/G3")
    path.write_bytes(b"garbage")
    dm._MEMO.clear()
    np.testing.assert_allclose(dm.get("L2-II/G3").acc, again.acc, atol=1e-12)
    with np.load(path) as z:  # and the file was rewritten
        np.testing.assert_allclose(z["acc"], again.acc, atol=1e-12)


def test_cache_key_follows_targets_and_version(monkeypatch):
    k = dm.cache_key("L1/G1")
    monkeypatch.setattr(dm, "GENERATOR_VERSION", "test")
    assert dm.cache_key("L1/G1") != k
    monkeypatch.undo()
    assert dm.cache_key("L1/G1") == k != dm.cache_key("L1/G2")


def test_cache_dir_from_env(monkeypatch, tmp_path):
    monkeypatch.setenv("RAILQUAKE_CACHE_DIR", str(tmp_path / "c"))
    assert dm.cache_dir() == tmp_path / "c"
    monkeypatch.delenv("RAILQUAKE_CACHE_DIR")
    assert "railquake" in str(dm.cache_dir())


def test_unknown_names_and_subsets(suite):
    with pytest.raises(ValueError, match=r"name: unknown design motion 'L3/G1'; allowed: L1/G0"):
        dm.get("L3/G1")
    with pytest.raises(ValueError, match=r"levels: unknown value 'L3'; allowed: L1, L2-I, L2-II"):
        solver.design_suite(levels=("L3",))
    with pytest.raises(ValueError, match=r"grounds: unknown value 'G8'; allowed: G0"):
        solver.design_suite(grounds=("G8",))
    sub = solver.design_suite(levels=("L2-II",), grounds=("G1", "G3"))
    assert list(sub) == ["L2-II/G1", "L2-II/G3"]
