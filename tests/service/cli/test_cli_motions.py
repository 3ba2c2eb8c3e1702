"""`railquake motions list` and `railquake motions show` (typer CliRunner)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from service.cli.app import app
from solver import design_motions as dm

AT2 = "RSN6_IMPVALL.I_I-ELC180-hor1.AT2"
runner = CliRunner()


@pytest.fixture(scope="module", autouse=True)
def cache_dir(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("RAILQUAKE_CACHE_DIR", str(tmp_path_factory.mktemp("cli-cache")))
    yield
    mp.undo()


def test_list_shows_all_24():
    res = runner.invoke(app, ["motions", "list"])
    assert res.exit_code == 0, res.output
    for name in dm.NAMES:
        assert name in res.output
    assert "RTRI standard wave" in res.output and "estimate:" in res.output
    m = dm.get("L2-II/G1")
    assert f"{m.pga_gal:.0f}" in res.output and f"{m.meta['d5_95_s']:.1f}" in res.output


def test_show_with_plot(tmp_path):
    out = tmp_path / "m.png"
    res = runner.invoke(app, ["motions", "show", "L2-I/G3", "--plot", str(out)])
    assert res.exit_code == 0, res.output
    assert "PGA" in res.output and "RTRI standard wave" in res.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_show_record_file(test_data, tmp_path):
    out = tmp_path / "r.png"
    res = runner.invoke(app, ["motions", "show", str(test_data / AT2), "--plot", str(out)])
    assert res.exit_code == 0, res.output
    assert "PGA 275" in res.output and "at2" in res.output
    assert out.is_file()


def test_show_errors(tmp_path):
    res = runner.invoke(app, ["motions", "show", "L9/G3"])
    assert res.exit_code != 0
    assert "neither a design motion" in res.output
    bad = tmp_path / "bad.txt"
    bad.write_text("1\n2\nnan\n")
    res = runner.invoke(app, ["motions", "show", str(bad), "--dt", "0.01", "--unit", "gal"])
    assert res.exit_code == 2
    assert "line 3" in res.output
