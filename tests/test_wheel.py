"""The wheel a user installs. Built from this tree (``pip wheel --no-deps``), installed into a
fresh virtual environment outside the repository with its core dependencies only (no extras),
it runs the command line and the bundled quick study from the installed package, and it does
not pull in the server stack (FastAPI, Celery, psycopg).

Costs (2-core machine, wheels from pip's cache or the local wheelhouse): ~5 s for the build,
~30 s for the environment and its install, ~20 s for the quick study, which compiles every numba
kernel afresh (an empty NUMBA_CACHE_DIR) and generates its design motion (an empty
RAILQUAKE_CACHE_DIR), ~15 s for the other commands. The environment is created once for the
module. Outside CI a missing piece (no ``venv``/``ensurepip``, no package index) skips with the
reason; under ``CI=true`` it fails.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CI = os.environ.get("CI", "").lower() == "true"
#: pip's words for an index it could not reach (as opposed to a package that is wrong)
NETWORK_TROUBLE = re.compile(
    r"NewConnectionError|Temporary failure in name resolution|Name or service not known|"
    r"Network is unreachable|Connection refused|ConnectTimeoutError|ReadTimeoutError|"
    r"Could not fetch URL|No matching distribution found|ProxyError|SSLError"
)
IGNORED = (".git", ".venv", "build", "dist", "__pycache__", ".pytest_cache", ".mypy_cache",
           ".ruff_cache", ".hypothesis", "*.egg-info", "*.nbi", "*.nbc")  # fmt: skip


def _unavailable(what: str, detail: str = "") -> None:
    msg = f"{what}{': ' + detail[-2000:] if detail else ''}"
    if CI:
        pytest.fail(f"CI=true and {msg}")
    pytest.skip(msg)


def _run(args: list[str | Path], *, env: dict[str, str], cwd: Path, timeout: float = 600):
    return subprocess.run(
        [str(a) for a in args], env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def _pip(args: list[str | Path], *, env: dict[str, str], cwd: Path, what: str) -> None:
    """Run a pip command; an unreachable index is 'unavailable', any other failure fails."""
    p = _run(args, env=env, cwd=cwd)
    if p.returncode != 0:
        out = p.stdout + p.stderr
        if NETWORK_TROUBLE.search(out):
            _unavailable(f"{what}: no package index", out)
        pytest.fail(f"{what} failed ({p.returncode}):\n{out[-4000:]}")


def _source_copy(dest: Path) -> Path:
    """The project's files as a commit would have them (tracked and new, not ignored), copied to
    ``dest``, so that building leaves no build/ or egg-info in the working tree."""
    p = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, capture_output=True, text=True,
    )  # fmt: skip
    if p.returncode == 0:
        for rel in filter(None, p.stdout.split("\0")):
            src = REPO / rel
            if src.is_file():  # a tracked file deleted in the working tree is not there
                (dest / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dest / rel)
    else:  # not a git checkout: the tree without its caches and environments
        shutil.copytree(REPO, dest, ignore=shutil.ignore_patterns(*IGNORED))
    return dest


@dataclass
class Installed:
    wheel: Path
    venv: Path
    work: Path  # the working directory of the commands: outside the repository
    env: dict[str, str]

    def bin(self, name: str) -> Path:
        return self.venv / "bin" / name

    def run(self, *args: str | Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
        return _run(list(args), env=self.env, cwd=self.work, timeout=timeout)

    def railquake(self, *args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
        p = self.run(self.bin("railquake"), *args, timeout=timeout)
        assert p.returncode == 0, (
            f"railquake {' '.join(args)}: {p.returncode}\n{p.stdout}\n{p.stderr}"
        )
        return p


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    root = tmp_path_factory.mktemp("wheel").resolve()
    assert REPO not in root.parents, f"{root} is inside the repository"
    base_env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("RAILQUAKE_", "PYTHON", "VIRTUAL_ENV", "CONDA", "NUMBA_"))
    }
    base_env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"

    src = _source_copy(root / "src")
    dist = root / "dist"
    _pip([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", dist, src],
         env=base_env, cwd=root, what="pip wheel")  # fmt: skip
    wheels = list(dist.glob("railquake-*.whl"))
    assert len(wheels) == 1, wheels

    venv = root / "venv"
    p = _run([sys.executable, "-m", "venv", venv], env=base_env, cwd=root)
    if p.returncode != 0:
        _unavailable("cannot create a virtual environment (venv/ensurepip)", p.stdout + p.stderr)
    python = venv / "bin" / "python"
    # the wheel alone: its core dependencies, no extras (pip's cache and configuration are
    # the user's, so that a second run downloads nothing). --no-compile: the modules imported
    # are byte-compiled when first imported instead of all at install (39 -> 24 s here)
    _pip([python, "-m", "pip", "install", "-q", "--no-compile", wheels[0]], env=base_env, cwd=root,
         what="pip install of the wheel")  # fmt: skip

    work = root / "work"
    work.mkdir()
    env = dict(base_env)
    env.update(
        PATH=f"{venv / 'bin'}{os.pathsep}{base_env.get('PATH', '')}",
        VIRTUAL_ENV=str(venv),
        RAILQUAKE_DATA_DIR=str(root / "data"),  # the default SQLite store goes here
        RAILQUAKE_CACHE_DIR=str(root / "cache"),  # design motions generated afresh
        NUMBA_CACHE_DIR=str(root / "numba"),  # every kernel compiled afresh
        MPLBACKEND="Agg",
    )
    return Installed(wheels[0], venv, work, env)


def test_wheel_contents_and_metadata(installed: Installed) -> None:
    with zipfile.ZipFile(installed.wheel) as whl:
        names = set(whl.namelist())
        meta = whl.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
        entry = whl.read(next(n for n in names if n.endswith(".dist-info/entry_points.txt")))
    assert {
        "service/study/examples/quick.toml",
        "service/study/examples/paper-table1.toml",
    } <= names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert "migrations/versions/0001_initial_schema.py" in names
    assert not any(n.startswith(("tests/", "bench/", "docs/")) for n in names)
    assert "License-Expression: MIT" in meta
    assert b"railquake = service.cli.app:app" in entry
    core = [
        ln for ln in meta.splitlines() if ln.startswith("Requires-Dist:") and "extra ==" not in ln
    ]
    for server_side in ("fastapi", "uvicorn", "celery", "redis", "psycopg", "plotly"):
        assert not any(server_side in ln for ln in core), (server_side, core)
    for extra in ("service", "celery", "postgres", "all", "dev"):
        assert f"Provides-Extra: {extra}" in meta


def test_installed_core_runs_the_quick_study(installed: Installed) -> None:
    p = installed.run(
        installed.bin("python"),
        "-c",
        "import service, solver; print(service.__file__, solver.__file__)",
    )
    assert p.returncode == 0, p.stderr
    assert all(Path(f).is_relative_to(installed.venv) for f in p.stdout.split()), p.stdout

    out = installed.railquake("--help").stdout
    assert "study" in out and "examples" in out and "motions" in out
    out = installed.railquake("examples").stdout
    assert "quick" in out and "paper-table1" in out
    assert installed.railquake("examples", "show", "quick").stdout.startswith("# ")

    p = installed.railquake("study", "run", "quick", "--workers", "2")
    assert "study 1 'quick': 200 cases" in p.stdout
    assert "study 1: done, 200/200 results" in p.stdout, p.stdout
    assert (installed.work.parent / "data" / "railquake.db").is_file()  # RAILQUAKE_DATA_DIR

    out = installed.railquake("study", "show", "1", "--correlation", "--ratios").stdout
    assert "Correlation detailed vs" in out and "Displacement ratio" in out
    installed.railquake("study", "export", "1", "--csv", "csv")
    assert (installed.work / "csv" / "cases.csv").read_text().count("\n") == 201
    installed.railquake("study", "report", "1", "--out", "figs")
    assert (installed.work / "figs" / "correlation.png").stat().st_size > 10_000
    assert "L2-II/G7" in installed.railquake("motions", "list").stdout


def test_the_server_stack_is_not_installed(installed: Installed) -> None:
    for module in ("fastapi", "uvicorn", "celery", "kombu", "redis", "psycopg", "plotly"):
        p = installed.run(installed.bin("python"), "-c", f"import {module}")
        assert p.returncode != 0 and "ModuleNotFoundError" in p.stderr, module
    # and the commands that need it say which extra, in one line
    for args, extra in [
        (("serve",), "railquake[service]"),
        (("worker", "--broker", "redis://127.0.0.1:1/0"), "railquake[celery]"),
        (("study", "run", "quick", "--broker", "redis://127.0.0.1:1/0"), "railquake[celery]"),
    ]:
        p = installed.run(installed.bin("railquake"), *args)
        assert p.returncode != 0 and extra in p.stderr, (args, p.stderr)
        assert "Traceback" not in p.stderr
    env = dict(installed.env, RAILQUAKE_DATABASE_URL="postgresql+psycopg://u:p@127.0.0.1:1/x")
    p = _run([installed.bin("railquake"), "study", "list"], env=env, cwd=installed.work)
    assert p.returncode == 1 and p.stderr.strip().splitlines() == [
        "error: postgresql+psycopg: the database driver psycopg is missing; for PostgreSQL: "
        "pip install 'railquake[postgres]'"
    ]
