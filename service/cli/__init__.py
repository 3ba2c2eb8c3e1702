"""The `railquake` command line (Typer): :mod:`service.cli.app` is its entry point."""
