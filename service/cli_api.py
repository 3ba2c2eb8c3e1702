"""`railquake serve` and `railquake token ...`: the HTTP API's commands (being built)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Attach the API commands (serve, token) to the top-level CLI ``app``."""
