"""The architecture holds: the layer contract of pyproject.toml ([tool.importlinter]) is kept,
no two modules import each other (directly or round a longer loop), and a deliberate upward
import or cycle makes the check fail (so that the check can fail at all).

The layers (docs/architecture.md §2): solver <- service.settings <- service.study <-
service.store <- worker | migrations <- service.api | service.cli.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("solver", "service", "worker", "migrations")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def import_cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """The groups of modules that import each other (strongly connected components of more
    than one module), by Tarjan's algorithm."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.find_modules_directly_imported_by(v)):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for m in sorted(graph.modules):
        if m not in index:
            visit(m)
    return groups


def _lint_imports(root: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` with the packages under ``root`` first on the import path."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache", "--config", str(root / "pyproject.toml")],
        cwd=root, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_the_layer_contract_is_kept():
    r = _lint_imports(REPO)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 kept, 0 broken" in r.stdout


def test_no_module_import_cycles():
    assert import_cycles(grimp.build_graph(*PACKAGES)) == []


def test_the_cycle_check_finds_a_cycle():
    graph = grimp.build_graph(*PACKAGES)
    graph.add_import(importer="service.store.models", imported="service.store.studies")
    assert ["service.store.models", "service.store.studies"] in import_cycles(graph)


@pytest.fixture
def tree_copy(tmp_path: Path) -> Path:
    """A copy of the packages and pyproject.toml, to break on purpose."""
    for p in PACKAGES:
        shutil.copytree(REPO / p, tmp_path / p, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


@pytest.mark.parametrize(
    ("module", "line"),
    [
        ("service/store/studies.py", "import worker.dispatch"),  # store -> runner: upward
        ("solver/motion.py", "from service import settings"),  # solver imports nothing of ours
        ("service/cli/study.py", "import service.api.app"),  # cli and api are independent
    ],
)
def test_an_upward_import_breaks_the_contract(tree_copy: Path, module: str, line: str):
    f = tree_copy / module
    f.write_text(f.read_text() + f"\n{line}  # deliberate\n")
    r = _lint_imports(tree_copy)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "BROKEN" in r.stdout and module.removesuffix(".py").replace("/", ".") in r.stdout
