"""The study files bundled with railquake: ``service/study/examples/*.toml``, package data in the
wheel, so that an installed railquake has them too (``railquake examples``).

A bundled example is named by its file's stem (``quick``, ``paper-table1``); its description is
the first comment line of the file. :func:`resolve` is how a command turns its study-file
argument into a path: an existing file is itself, a bare name (no directory, no suffix) that is
not a file is the bundled example of that name, and anything else is left for the reader of the
file to report.
"""

from __future__ import annotations

from pathlib import Path

#: the directory of the bundled study files (inside the installed package)
DIRECTORY = Path(__file__).resolve().parent


class UnknownExample(LookupError):
    """A name that is neither a study file nor a bundled example; the message lists them."""


def names() -> list[str]:
    """The bundled examples' names, sorted."""
    return sorted(p.stem for p in DIRECTORY.glob("*.toml"))


def path(name: str) -> Path:
    """The file of the bundled example ``name`` (:class:`UnknownExample` if there is none)."""
    p = DIRECTORY / f"{name}.toml"
    if not name or Path(name).name != name or not p.is_file():
        raise UnknownExample(
            f"{name}: no bundled example of that name (bundled: {', '.join(names())}; "
            "see railquake examples)"
        )
    return p


def description(name: str) -> str:
    """The first comment line of the bundled example ``name``, without its ``#``."""
    for line in path(name).read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
    return ""


def text(name: str) -> str:
    """The content of the bundled example ``name``."""
    return path(name).read_text(encoding="utf-8")


def is_bare_name(arg: str | Path) -> bool:
    """Whether ``arg`` names something without being a path: no directory, no suffix."""
    s = str(arg)
    return bool(s) and Path(s).name == s and not Path(s).suffix and s not in (".", "..")


def resolve(arg: str | Path) -> Path:
    """The study file a command argument designates: ``arg`` itself when it is an existing file
    or looks like a path; the bundled example when it is a bare name that is not a file
    (:class:`UnknownExample`, listing the bundled ones, when there is no such example)."""
    p = Path(arg)
    if p.is_file() or not is_bare_name(arg):
        return p
    if str(arg) in names():
        return path(str(arg))
    if p.exists():  # a directory: its reader says so
        return p
    raise UnknownExample(
        f"{arg}: no such study file, and no bundled example of that name "
        f"(bundled: {', '.join(names())}; see railquake examples)"
    )
