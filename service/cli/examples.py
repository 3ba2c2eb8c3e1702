"""`railquake examples`: the study files bundled with railquake (service.study.examples).

``railquake examples`` lists them with their descriptions, ``examples show NAME`` prints one and
``examples copy NAME DIR`` writes it out for editing. ``railquake study run NAME`` runs one as
it is.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from service.cli.friendly import friendly
from service.study import examples

app = typer.Typer(
    help="The bundled example studies (run one with: railquake study run NAME).",
    invoke_without_command=True,
)


@app.callback()
def examples_list(ctx: typer.Context) -> None:
    """List the bundled example studies; `show NAME` prints one, `copy NAME DIR` writes it out."""
    if ctx.invoked_subcommand is not None:
        return
    table = Table(title="bundled example studies", title_justify="left")
    table.add_column("name", style="bold", no_wrap=True)
    table.add_column("description")
    for name in examples.names():
        table.add_row(name, examples.description(name))
    console = Console()
    console.print(table)
    console.print(
        "run one: railquake study run NAME; edit a copy: railquake examples copy NAME DIR",
        highlight=False,
    )


@app.command("show")
@friendly
def examples_show(
    name: str = typer.Argument(..., help="example name (see railquake examples)"),
) -> None:
    """Print a bundled example study file."""
    typer.echo(examples.text(name), nl=False)


@app.command("copy")
@friendly
def examples_copy(
    name: str = typer.Argument(..., help="example name (see railquake examples)"),
    directory: Path = typer.Argument(Path("."), help="directory to write NAME.toml into"),
    force: bool = typer.Option(False, "--force", help="overwrite an existing file"),
) -> None:
    """Write a bundled example study file into DIR (as NAME.toml) for editing."""
    content = examples.text(name)
    directory.mkdir(parents=True, exist_ok=True)
    target = directory / f"{name}.toml"
    if target.exists() and not force:
        raise FileExistsError(f"{target}: exists (--force to overwrite)")
    target.write_text(content, encoding="utf-8")
    typer.echo(str(target))
