"""`railquake study show ID --train-model`, `study export` and `study report` on a study planted
with known α* results (tests/train_model_planting.py) in the local SQLite store, and the one-line
error of a study without the train action model."""

from __future__ import annotations

import pytest
from train_model_planting import DEFINITION, plant
from typer.testing import CliRunner

from service.cli.app import app
from service.settings import get_settings
from service.store import db


@pytest.fixture
def cli(rq_env, monkeypatch):  # type: ignore[no-untyped-def]
    monkeypatch.setenv("COLUMNS", "220")  # rich: wide enough for the tables' rows
    db.dispose_engines()
    runner = CliRunner()

    def run(*args: str):  # type: ignore[no-untyped-def]
        return runner.invoke(app, list(args))

    assert run("db", "upgrade").exit_code == 0
    yield run
    db.dispose_engines()


def _plant(**kw):  # type: ignore[no-untyped-def]
    return plant(db.database_url(), get_settings().local_owner, **kw)[1]


def test_study_show_train_model(cli, tmp_path):
    sid = _plant()
    r = cli("study", "show", str(sid), "--train-model")
    assert r.exit_code == 0, r.output
    out = r.output
    assert "Train action model of study" in out and "35 of 36 detailed cases with α*" in out
    assert "Participating train mass α* (× M_t" in out and "α* median (× M_t)" in out
    assert "Recommended design α" in out and "≥ 90 % of the cases" in out
    l1 = next(line for line in out.splitlines() if "L1" in line and "all structures" in line
              and "1.100" in line)  # fmt: skip
    assert "91.7" in l1  # 11 of the 12 L1 cases are conservative at α = 1.1
    assert "no α in [0, 2] is conservative for 90 %" in out  # L2-I
    assert "Median α* (× M_t), L2-I" in out and "(1 no root)" in out
    assert "Peak structure displacement" not in out  # no spectra with --train-model
    r = cli("study", "show", str(sid), "--train-model", "--share", "0.5")
    assert r.exit_code == 0 and "≥ 50 % of the cases" in r.output
    r = cli("study", "export", str(sid), "--csv", str(tmp_path / "csv"))
    assert r.exit_code == 0 and "train_model.csv" in r.output
    assert len((tmp_path / "csv" / "train_model.csv").read_text().splitlines()) == 37
    r = cli("study", "report", str(sid), "--out", str(tmp_path / "fig"))
    assert r.exit_code == 0, r.output
    for name in ("alpha_star_map.png", "alpha_error_L1.png", "alpha_error_L2-I.png",
                 "alpha_error_sine_200gal.png"):  # fmt: skip
        assert (tmp_path / "fig" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_study_without_the_train_action_model_is_one_line(cli, tmp_path):
    sid = _plant(definition={**DEFINITION, "name": "one", "models": ["simplified"]})
    r = cli("study", "show", str(sid), "--train-model")
    assert r.exit_code == 1
    assert r.output.strip() == (
        f"error: study {sid} has only the simplified model: the train action model needs both "
        "models (simplified and detailed)"
    )
    r = cli("study", "report", str(sid), "--out", str(tmp_path / "fig"))
    assert r.exit_code == 0 and "alpha_" not in r.output  # no train figures, no error
    r = cli("study", "export", str(sid), "--csv", str(tmp_path / "csv"))
    assert r.exit_code == 0 and "train_model.csv" not in r.output
    sid = _plant(with_alpha=False)
    r = cli("study", "show", str(sid), "--train-model")
    assert r.exit_code == 1 and len(r.output.strip().splitlines()) == 1
    assert r.output.startswith(f"error: study {sid} has no α* stored")
    r = cli("study", "show", "999", "--train-model")
    assert r.exit_code == 1 and "error: study 999: not found" in r.output
