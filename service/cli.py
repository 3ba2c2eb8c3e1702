"""The `railquake` command line: studies, workers, the database and motions."""

from __future__ import annotations

import typer

from service import cli_api, cli_motions

app = typer.Typer(
    help="railquake: seismic train-structure interaction studies.", no_args_is_help=True
)
app.add_typer(cli_motions.app, name="motions")
cli_api.register(app)


@app.command()
def version() -> None:
    """Print the railquake version."""
    from importlib.metadata import version as _v

    typer.echo(_v("railquake"))


if __name__ == "__main__":
    app()
