"""Shared pytest fixtures for the solver tests: locating the project's shared data directory."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest_plugins = ["services"]  # tests/services.py: PostgreSQL/Redis fixtures

REPO = Path(__file__).resolve().parents[1]


def find_shared_data() -> Path:
    """The shared data directory (El Centro record, ...).

    Looked up in order: the environment variable ``RAILQUAKE_SHARED_DATA``,
    ``<repo>/../shared/data`` and ``/work/shared/data``.
    Raises FileNotFoundError naming every place tried.
    """
    tried = []
    env = os.environ.get("RAILQUAKE_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates += [REPO.parent / "shared" / "data", Path("/work/shared/data")]
    for c in candidates:
        tried.append(str(c))
        if c.is_dir():
            return c
    raise FileNotFoundError("shared data directory not found; tried: " + ", ".join(tried))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of the shared data directory (see :func:`find_shared_data`)."""
    return find_shared_data()
