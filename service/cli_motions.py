"""`railquake motions ...`: list the design-motion suite and show one motion (being built)."""

from __future__ import annotations

import typer

app = typer.Typer(help="Design-earthquake motions and imported records.", no_args_is_help=True)
