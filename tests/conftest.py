"""Shared pytest fixtures: the reference data kept in the repository (``tests/data``).

``tests/`` is on ``sys.path`` through this conftest (pytest's default ``prepend`` import mode),
so test modules in subfolders import helpers such as ``opensees_reference`` by name. The test
folders mirror the packages (``tests/solver/`` ...) and have no ``__init__.py``; with only
``tests/`` on ``sys.path`` such a folder would stand in for the package of the same name as an
empty namespace package (the editable install's finder runs after the path finder), so
pyproject.toml's ``pythonpath = ["."]`` puts the repository root on it too.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

pytest_plugins = ["services"]  # tests/services.py: PostgreSQL/Redis fixtures

#: the recorded motions and textbook values the tests read (sources: tests/data/README.md)
TEST_DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def test_data() -> Path:
    """The directory ``tests/data`` (El Centro records; see its README.md)."""
    return TEST_DATA
