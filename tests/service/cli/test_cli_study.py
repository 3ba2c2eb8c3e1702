"""The `railquake study ...` / `db upgrade` commands: a real local run on SQLite, the tables,
exports and figures, and one-line errors with a non-zero exit for bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from service.cli.app import app
from service.store import db, studies

REPO = Path(__file__).resolve().parents[3]
STUDY = """
name = "cli"
[structure]
T_eq = [0.5, 1.0]
w_s = [18, 350]
[suites.sine]
periods = { start = 0.3, stop = 3.0, count = 5 }
amplitudes_gal = [200]
"""


@pytest.fixture
def cli(rq_env, tmp_path):  # type: ignore[no-untyped-def]
    db.dispose_engines()
    runner = CliRunner()

    def run(*args: str):  # type: ignore[no-untyped-def]
        return runner.invoke(app, list(args))

    yield run
    db.dispose_engines()


def test_study_run_show_export_report(cli, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(STUDY)
    r = cli("db", "upgrade")
    assert r.exit_code == 0 and "revision" in r.output
    r = cli("study", "run", str(f), "--workers", "2")
    assert r.exit_code == 0, r.output
    assert "study 1 'cli': 20 cases" in r.output and "study 1: done, 20/20 results" in r.output
    r = cli("study", "status", "1")
    assert r.exit_code == 0 and "done" in r.output and "simplified" in r.output
    r = cli("study", "show", "1")
    assert r.exit_code == 0 and "Peak structure displacement (mm), sine 200 gal" in r.output
    r = cli("study", "show", "1", "--correlation", "--ratios")
    assert r.exit_code == 0 and "needs both models" in r.output
    r = cli("study", "export", "1", "--csv", str(tmp_path / "csv"))
    assert r.exit_code == 0
    lines = (tmp_path / "csv" / "cases.csv").read_text().splitlines()
    assert len(lines) == 21 and lines[0].startswith("case_id,model,T_eq_s")
    r = cli("study", "report", "1", "--out", str(tmp_path / "fig"))
    assert r.exit_code == 0
    png = tmp_path / "fig" / "spectra_200gal.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = cli("study", "list")
    assert r.exit_code == 0 and "cli" in r.output
    r = cli("study", "cancel", "1")
    assert r.exit_code == 0 and "done" in r.output  # a finished study stays done


def test_study_resume_computes_the_missing_cases(cli, tmp_path):
    """A study stopped half-way (cancelled, with half its results and a batch start left
    behind) is completed by `study resume`: only the missing cases, nothing stored twice."""
    from sqlalchemy import delete, func, select

    from service.store.models import Case, ResultRow, Study

    f = tmp_path / "s.toml"
    f.write_text(STUDY)
    assert cli("study", "run", str(f), "--workers", "1").exit_code == 0
    with db.session_scope() as s:
        ids = list(s.scalars(select(Case.id).where(Case.study_id == 1).order_by(Case.idx)))
        s.execute(delete(ResultRow).where(ResultRow.case_id.in_(ids[10:])))
        s.get(Study, 1).n_results = 10
        s.get(Study, 1).status = "cancelled"
        studies.count_start(s, 1, 0)
    r = cli("study", "resume", "1", "--workers", "2")
    assert r.exit_code == 0, r.output
    assert "cancelled, 10 of 20 cases missing" in r.output and "study 1: done, 20/20" in r.output
    with db.session_scope() as s:
        assert s.scalar(select(func.count()).where(ResultRow.study_id == 1)) == 20
    r = cli("study", "resume", "1")
    assert r.exit_code == 0 and "study 1 is done: 20/20 results" in r.output
    assert "error: study 9: not found" in cli("study", "resume", "9").output


def test_resume_of_a_running_study_needs_force(cli, tmp_path):
    """The policy the API follows too: a queued or running study is refused (its batches may be
    on their way), unless --force says its run was interrupted (a killed process)."""
    from sqlalchemy import delete

    from service.store.models import ResultRow, Study

    f = tmp_path / "s.toml"
    f.write_text(STUDY)
    assert cli("study", "run", str(f), "--workers", "1").exit_code == 0
    with db.session_scope() as s:  # as a local run killed half-way leaves it
        s.execute(delete(ResultRow).where(ResultRow.study_id == 1, ResultRow.case_id > 5))
        s.get(Study, 1).n_results = 5
        s.get(Study, 1).status = "running"
    r = cli("study", "resume", "1")
    assert r.exit_code == 1 and "study 1 is running" in r.output and "force" in r.output
    r = cli("study", "resume", "1", "--force", "--workers", "1")
    assert r.exit_code == 0, r.output
    assert "was running, 15 of 20 cases missing" in r.output and "study 1: done, 20/20" in r.output


@pytest.mark.parametrize(
    "args, message",
    [
        (("study", "status", "42"), "error: study 42: not found"),
        (("study", "run", "/no/such/file.toml"), "cannot read the study file"),
        (("study", "export", "42", "--csv", "/tmp/x"), "error: study 42: not found"),
        (("worker",), "error: no broker"),
        (("study", "run", "EXAMPLE", "--broker", "redis://127.0.0.1:1/0"), "unreachable"),
    ],
)
def test_errors_are_one_line(cli, args, message):
    example = str(REPO / "service" / "study" / "examples" / "quick.toml")
    r = cli(*(example if a == "EXAMPLE" else a for a in args))
    assert r.exit_code == 1
    assert message in r.output
    assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
    assert r.exception is None or isinstance(r.exception, SystemExit)


def test_bad_study_file_names_the_field(cli, tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(STUDY.replace("T_eq = [0.5, 1.0]", "T_eq = [0.5, -1.0]"))
    r = cli("study", "run", str(f))
    assert r.exit_code == 1
    expected = "structure.T_eq[1]: Input should be greater than or equal to 0.02"
    assert r.output.strip() == f"error: {f}: {expected}"
    f.write_text(STUDY.replace('name = "cli"', 'name = "cli"\nmodels = ["simplified"] * 2'))
    r = cli("study", "run", str(f))
    assert r.exit_code == 1 and "not valid TOML" in r.output


def test_broker_error_stores_no_study(cli, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(STUDY)
    r = cli("study", "run", str(f), "--broker", "redis://:pw@127.0.0.1:1/0")
    assert r.exit_code == 1 and "pw" not in r.output  # the password is not printed
    r = cli("study", "list")
    assert "(0 of 0)" in r.output


def test_too_large_study_is_refused(cli, tmp_path, rq_env):
    rq_env(max_cases_per_study=10)
    f = tmp_path / "s.toml"
    f.write_text(STUDY)
    r = cli("study", "run", str(f))
    assert r.exit_code == 1
    assert "20 cases; at most 10 are allowed" in r.output


def test_real_process_has_no_traceback(tmp_path):
    env = {"RAILQUAKE_DATA_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"}
    p = subprocess.run(
        [sys.executable, "-m", "service.cli", "study", "show", "7"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert p.returncode == 1
    assert p.stderr.strip() == "error: study 7: not found" and p.stdout == ""
