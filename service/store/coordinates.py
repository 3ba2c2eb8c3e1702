"""Matching the stored coordinates of a study's cases (floats: T_eq s, w_s kN/m, amplitudes gal,
periods s) to the values a caller asks for, with a relative tolerance instead of ``==``."""

from __future__ import annotations

from sqlalchemy import ColumnElement
from sqlalchemy.orm import QueryableAttribute

__all__ = ["near"]

#: relative tolerance of :func:`near` (a value typed as 0.1 matches a stored 0.1 + 1 ulp)
REL_TOL = 1e-9


def near(column: QueryableAttribute[float], value: float) -> ColumnElement[bool]:
    """``column`` within ``1e-9 * max(1, |value|)`` of ``value`` (in the column's unit)."""
    tol = REL_TOL * max(1.0, abs(value))
    return column.between(value - tol, value + tol)
