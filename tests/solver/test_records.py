"""Record import (solver.records): PEER .AT2, K-NET/KiK-net ASCII, column files, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from solver import records
from solver.motion import MAX_SAMPLES
from solver.units import GAL, G

AT2 = "RSN6_IMPVALL.I_I-ELC180-hor1.AT2"


def knet_text(
    counts: np.ndarray,
    freq: str = "100Hz",
    scale: str = "7845(gal)/8223790",
    max_acc: float | None = None,
    direction: str = "N-S",
) -> str:
    """A K-NET ASCII file in NIED's published layout (17 header lines, 8 counts a line)."""
    num, den = (float(x) for x in scale.replace("(gal)", "").split("/"))
    if max_acc is None:
        gal = counts * num / den
        max_acc = float(np.max(np.abs(gal - gal.mean())))
    head = [
        ("Origin Time", "2011/03/11 14:46:00"),
        ("Lat.", "38.103"),
        ("Long.", "142.860"),
        ("Depth. (km)", "24"),
        ("Mag.", "9.0"),
        ("Station Code", "MYG004"),
        ("Station Lat.", "38.7294"),
        ("Station Long.", "141.0218"),
        ("Station Height(m)", "230"),
        ("Record Time", "2011/03/11 14:46:31"),
        ("Sampling Freq(Hz)", freq),
        ("Duration Time(s)", f"{counts.size / 100:g}"),
        ("Dir.", direction),
        ("Scale Factor", scale),
        ("Max. Acc. (gal)", f"{max_acc:.3f}"),
        ("Last Correction", "2011/03/11 14:46:16"),
        ("Memo.", ""),
    ]
    lines = [f"{k:<18}{v}" for k, v in head]
    for i in range(0, counts.size, 8):
        lines.append(" ".join(f"{int(c):d}" for c in counts[i : i + 8]))
    return "\n".join(lines) + "\n"


def synthetic_counts(n: int = 3000, offset: int = -39000, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    sig = 2.0e5 * np.sin(2 * np.pi * 1.3 * t) * np.exp(-(((t - 12) / 5) ** 2))
    return np.round(offset + sig + 500 * rng.standard_normal(n)).astype(np.int64)


# ---------------------------------------------------------------------------- PEER AT2
def test_at2_el_centro(test_data):
    m = records.read(test_data / AT2)
    assert m.n == 5372
    assert m.dt == pytest.approx(0.01)
    assert m.meta["source_format"] == "at2"
    assert m.pga_gal * GAL / G == pytest.approx(0.281, rel=0.01)
    assert m.name == AT2


def test_at2_detected_from_bytes_and_old_header(test_data):
    text = (test_data / AT2).read_text()
    lines = text.splitlines()
    lines[3] = "  5372    0.0100    NPTS, DT"
    m = records.read_bytes("\n".join(lines).encode(), name="x")
    assert m.n == 5372 and m.meta["source_format"] == "at2"
    assert len(m.meta["sha256"]) == 64


def test_at2_wrong_units_line(test_data):
    lines = (test_data / AT2).read_text().splitlines()
    lines[2] = "VELOCITY TIME SERIES IN UNITS OF CM/S"
    with pytest.raises(ValueError, match="line 3: expected 'ACCELERATION"):
        records.read_text("\n".join(lines), format="at2")
    lines[2] = "ACCELERATION TIME SERIES IN UNITS OF FURLONG/FORTNIGHT2"
    with pytest.raises(ValueError, match="line 3: unknown acceleration unit 'FURLONG"):
        records.read_text("\n".join(lines))


def test_at2_count_mismatch_and_nan(test_data):
    lines = (test_data / AT2).read_text().splitlines()
    with pytest.raises(
        ValueError, match=r"line 1078: file ends after 5370 values; line 4 declares NPTS"
    ):
        records.read_text("\n".join(lines[:-1]), format="at2")
    bad = list(lines)
    bad[10] = bad[10].replace(bad[10].split()[2], "NaN")
    with pytest.raises(ValueError, match=r"line 11: expected numbers, found 'NaN'"):
        records.read_text("\n".join(bad))
    bad = list(lines)
    bad[3] = "NPTS=   5372, DT=   0 SEC"
    with pytest.raises(ValueError, match="line 4: DT = 0"):
        records.read_text("\n".join(bad))
    bad = list(lines)
    bad[3] = f"NPTS=   {MAX_SAMPLES + 1}, DT=   .0100 SEC"
    with pytest.raises(ValueError, match="line 4: NPTS = 1000001; at most 1000000"):
        records.read_text("\n".join(bad))


# ---------------------------------------------------------------------------- K-NET
def test_knet_scale_mean_and_max_acc(tmp_path):
    counts = synthetic_counts()
    path = tmp_path / "MYG0041103111446.NS"
    path.write_text(knet_text(counts))
    m = records.read(path)
    assert m.meta["source_format"] == "knet"
    assert m.dt == pytest.approx(0.01)
    assert m.n == counts.size
    assert abs(float(np.mean(m.acc))) < 1e-9  # mean removed
    expected = (counts - counts.mean()) * 7845 / 8223790
    np.testing.assert_allclose(m.acc / GAL, expected, rtol=1e-12, atol=1e-9)
    assert abs(records.pga_check(m)) < 0.005
    assert m.meta["station"] == "MYG004"


def test_kiknet_200hz(tmp_path):
    counts = synthetic_counts(4000, offset=1200, seed=3)
    text = knet_text(counts, freq="200Hz", scale="3920(gal)/6170270", direction="4")
    m = records.read_text(text, name="IWTH251103111446.EW2")
    assert m.dt == pytest.approx(0.005)
    assert abs(records.pga_check(m)) < 0.005


def test_knet_bad_headers():
    counts = synthetic_counts(200)
    text = knet_text(counts).splitlines()
    bad = list(text)
    bad[13] = "Scale Factor      7845/8223790"
    with pytest.raises(ValueError, match=r"line 14: expected 'Scale Factor <a>\(gal\)/<b>'"):
        records.read_text("\n".join(bad))
    bad = list(text)
    bad[5] = "Stationcode MYG004"
    with pytest.raises(ValueError, match="line 6: expected the K-NET header field 'Station Code'"):
        records.read_text("\n".join(bad), format="knet")
    with pytest.raises(ValueError, match="no samples found"):
        records.read_text("\n".join(text[:17]), format="knet")
    with pytest.raises(ValueError, match="K-NET/KiK-net files are in gal"):
        records.read_text("\n".join(text), unit="g")


# ---------------------------------------------------------------------------- columns
def test_two_column_csv_with_header():
    t = np.arange(500) * 0.02
    a = 100 * np.sin(t)
    text = "time_s,acc_gal\n" + "\n".join(f"{x:.2f},{y:.6f}" for x, y in zip(t, a, strict=True))
    m = records.read_text(text, unit="gal")
    assert m.meta["source_format"] == "two-column"
    assert m.dt == pytest.approx(0.02)
    np.testing.assert_allclose(m.acc, a * GAL, atol=1e-8)


def test_two_column_nonuniform_step():
    text = "# t a\n0.00 1\n0.01 2\n0.02 3\n0.04 4\n0.05 5\n"
    with pytest.raises(ValueError, match=r"line 5: time step 0.02 s differs from 0.01 s"):
        records.read_text(text, format="two-column", unit="g")


def test_two_column_needs_unit_and_known_unit():
    text = "0 1\n0.01 2\n0.02 3\n"
    with pytest.raises(ValueError, match="unit: required"):
        records.read_text(text)
    with pytest.raises(ValueError, match="unit: unknown acceleration unit 'furlong'"):
        records.read_text(text, unit="furlong")
    m = records.read_text(text, unit="m/s^2")
    assert m.acc[2] == pytest.approx(3.0)


def test_one_column(tmp_path):
    p = tmp_path / "wave.txt"
    p.write_text("\n".join(str(v) for v in [0.0, 0.1, -0.2, 0.05, 0.0]))
    m = records.read(p, dt=0.005, unit="g")
    assert m.meta["source_format"] == "one-column"
    assert m.n == 5 and m.dt == 0.005
    assert m.pga_gal == pytest.approx(0.2 * G / GAL)
    with pytest.raises(ValueError, match="dt: required"):
        records.read(p, unit="g")


def test_bad_column_files():
    with pytest.raises(ValueError, match="no samples found"):
        records.read_text("# nothing here\n\n", dt=0.01, unit="gal")
    with pytest.raises(ValueError, match=r"line 3: expected numbers, found 'nan'"):
        records.read_text("1\n2\nnan\n4\n", dt=0.01, unit="gal")
    with pytest.raises(ValueError, match=r"line 2: expected numbers, found 'abc'"):
        records.read_text("acc\nabc\n3\n", dt=0.01, unit="gal")
    with pytest.raises(ValueError, match="binary content"):
        records.read_bytes(b"\x00\x01\x02", dt=0.01, unit="gal")
    with pytest.raises(ValueError, match="format: unknown record format 'mseed'"):
        records.read_text("1\n2\n", format="mseed")


def test_too_many_samples():
    text = "0\n" * (MAX_SAMPLES + 1)
    with pytest.raises(ValueError, match=r"line 1000001: more than 1000000 samples"):
        records.read_text(text, dt=0.01, unit="gal")


def test_at2_fortran_exponents_and_run_together_numbers():
    text = (
        "PEER NGA STRONG MOTION DATABASE RECORD\nx\n"
        "ACCELERATION TIME SERIES IN UNITS OF G\nNPTS=    4, DT=   .0100 SEC\n"
        "  -.1000000D-02-.2000000E-02\n .3E-02 .4E-02\n"
    )
    m = records.read_text(text)
    np.testing.assert_allclose(m.acc / G, [-0.001, -0.002, 0.003, 0.004])
    with pytest.raises(ValueError, match=r"line 6: more values than NPTS = 3"):
        records.read_text(text.replace("NPTS=    4", "NPTS=    3"))
