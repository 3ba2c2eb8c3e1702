"""Named results of one analysis (a structure under one motion), shared by both train models."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STATUSES = ("ok", "wheel_unloaded", "derailed", "diverged")


@dataclass
class Result:
    """Peaks and outcome of one analysis. SI units: m, m/s, m/s^2, N, J, s.

    ``status`` is ``"ok"`` or ``"diverged"`` (a step whose Newton iterations did not converge;
    the run stopped there and the peaks are those reached until then); the detailed model adds
    ``"wheel_unloaded"`` and ``"derailed"``. ``converged`` is ``status != "diverged"``.
    ``history`` (``record=True``) maps names to arrays: ``t`` (s), ``disp`` (m, structure
    relative to the ground), ``vel`` (m/s), ``acc_abs`` (m/s^2, absolute), ``force`` (N,
    restoring force), and more for the detailed model. ``energy`` holds the energy balance terms
    (J): ``input``, ``kinetic``, ``damping``, ``hysteretic`` and ``error`` (relative).
    """

    max_disp_m: float
    residual_disp_m: float
    max_abs_acc_m_s2: float
    status: str
    n_steps: int
    dt: float
    max_force_N: float = 0.0
    newton_iterations: int = 0
    energy: dict[str, float] = field(default_factory=dict)
    history: dict[str, np.ndarray] | None = None
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        """True unless a step failed to converge."""
        return self.status != "diverged"

    @property
    def max_disp_mm(self) -> float:
        """Peak |structure displacement|, mm."""
        return self.max_disp_m * 1e3

    def summary(self) -> dict[str, float | int | str]:
        """All scalar outcomes (fields of this class or a subclass, and ``extra``), no history.

        This is what a store keeps for a case: SI units, names as the attributes.
        """
        from dataclasses import fields

        out: dict[str, float | int | str] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (bool, int, float, str, np.floating, np.integer)):
                out[f.name] = value.item() if isinstance(value, np.generic) else value
        for k, v in self.energy.items():
            out[f"energy_{k}"] = float(v)
        for k, v in self.extra.items():
            out[k] = v
        return out
