"""The CLI's error contract: an expected failure of a command is one line, ``error: ...`` on
stderr, and exit status 1 (usage errors are Typer's, status 2); never a traceback."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from sqlalchemy.exc import SQLAlchemyError

F = TypeVar("F", bound=Callable[..., Any])


def one_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type's name when it has none)."""
    msg = str(exc).strip().splitlines()
    return msg[0] if msg else type(exc).__name__


def friendly(fn: F) -> F:
    """Turn the expected failures of a command into ``error: <one line>`` and exit status 1."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort):
            raise
        except (ValueError, LookupError, OSError, RuntimeError) as exc:
            typer.echo(f"error: {one_line(exc)}", err=True)
            raise typer.Exit(1) from None
        except SQLAlchemyError as exc:
            orig = getattr(exc, "orig", None)
            typer.echo(f"error: database: {one_line(orig or exc)}", err=True)
            raise typer.Exit(1) from None

    return wrapper  # type: ignore[return-value]
