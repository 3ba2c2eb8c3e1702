"""Physical constants and unit conversions used at railquake's edges (SI inside)."""

from __future__ import annotations

G = 9.80665  # standard gravity, m/s^2
GAL = 0.01  # 1 gal = 1 cm/s^2 = 0.01 m/s^2

#: factors that turn an acceleration in the named unit into m/s^2
ACC_UNITS: dict[str, float] = {"gal": GAL, "m/s2": 1.0, "g": G}


def acc_factor(unit: str) -> float:
    """Return the factor converting an acceleration in ``unit`` to m/s^2.

    ``unit`` is one of ``"gal"`` (cm/s^2), ``"m/s2"`` or ``"g"``; anything else raises
    ``ValueError`` naming the allowed values.
    """
    try:
        return ACC_UNITS[unit]
    except (KeyError, TypeError):
        raise ValueError(
            f"unit: unknown acceleration unit {unit!r}; allowed: {', '.join(ACC_UNITS)}"
        ) from None
