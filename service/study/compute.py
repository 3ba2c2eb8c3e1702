"""Computing one case of a study: its structure, input motion and vehicle built from the study
definition, and the solver run (no SQL: stored records come in through a callable).

Every worker process caches what consecutive cases share (a study has at most 100 × 100
structures, and the expansion order is model, motion, T_eq, w_s).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import solver
from service.study.expansion import CaseCoords
from service.study.schema import StudyDefinition
from solver import design_motions


class NotRunnable(ValueError):
    """The study asks for something the solver does not have (the API answers 422)."""


@lru_cache(maxsize=512)
def _sine_motion(
    period: float, amplitude_gal: float, cycles: int, ramp: float, free: float
) -> solver.Motion:
    return solver.Motion.sine(
        period, amplitude_gal, cycles=cycles, ramp_cycles=ramp, free_vibration=free
    )


@lru_cache(maxsize=1024)
def _structure(
    T_eq: float, w_s: float, k_hy: float, k_hmax: float, hysteresis: str, damping: float
) -> solver.Structure:
    return solver.Structure(
        T_eq, w_s, k_hy=k_hy, k_hmax=k_hmax, hysteresis=hysteresis, damping=damping
    )


@lru_cache(maxsize=64)
def _design_motion(name: str) -> solver.Motion:
    return design_motions.get(name)


@lru_cache(maxsize=16)
def _vehicle(preset: str, overrides: tuple[tuple[str, float], ...]) -> solver.Vehicle:
    factory = getattr(solver.Vehicle, preset, None)
    if factory is None:
        raise NotRunnable(f"vehicle.preset: unknown preset {preset!r}")
    v: solver.Vehicle = factory()
    if overrides:
        names = {f.name for f in dataclasses.fields(v)}
        bad = [k for k, _ in overrides if k not in names]
        if bad:
            raise NotRunnable(
                f"vehicle.overrides: unknown field(s) {', '.join(bad)}; "
                f"allowed: {', '.join(sorted(names))}"
            )
        try:
            v = dataclasses.replace(v, **dict(overrides))
        except (TypeError, ValueError) as exc:
            raise NotRunnable(f"vehicle.overrides: {exc}") from None
    return v


def vehicle_for(defn: StudyDefinition) -> solver.Vehicle:
    """The solver.Vehicle of a study (preset with overrides applied); :class:`NotRunnable` for
    an unknown preset or field, or a value the vehicle refuses."""
    return _vehicle(defn.vehicle.preset, tuple(sorted(defn.vehicle.overrides.items())))


def check_runnable(defn: StudyDefinition) -> None:
    """Raise :class:`NotRunnable` when the vehicle or a design motion of ``defn`` does not exist
    (what the schema cannot know; stored records are checked by the store)."""
    if "detailed" in defn.models:
        vehicle_for(defn)
    if defn.suites.design is not None:
        for name in defn.suites.design.names():
            try:
                design_motions.target(name)
            except (ValueError, KeyError) as exc:
                raise NotRunnable(f"suites.design: {exc}") from None


def build_motion(
    defn: StudyDefinition,
    c: CaseCoords,
    records: Callable[[int], solver.Motion] | None = None,
) -> solver.Motion:
    """The input motion of case ``c`` (m/s^2); ``records(id)`` gives a stored one."""
    if c.wave == "sine":
        s = defn.suites.sine
        if s is None:
            raise ValueError("case: a sine case in a study without a sine suite")
        return _sine_motion(
            c.period_s, c.amplitude_gal, s.cycles, s.ramp_cycles, s.free_vibration_s
        )
    if c.wave.startswith("design:"):
        return _design_motion(c.wave.removeprefix("design:"))
    if c.wave.startswith("record:"):
        if records is None:
            raise ValueError(f"case: {c.wave} needs the stored motions")
        return records(int(c.wave.removeprefix("record:")))
    raise ValueError(f"case: unknown wave {c.wave!r}")


#: detailed runs that went to the end of the motion: their peak can be matched
USABLE = ("ok", "wheel_unloaded")


def train_action_for(
    defn: StudyDefinition,
    c: CaseCoords,
    detailed: solver.Result,
    records: Callable[[int], solver.Motion] | None = None,
) -> dict[str, Any] | None:
    """The train action entries of detailed case ``c`` (``solver.TrainAction.summary()``, the
    keys ``alpha_*`` and ``ratio_alpha_*``, plus ``alpha_compute_s``), or None when the study
    does not compute them or the detailed run stopped early (derailed, diverged: no peak to
    match)."""
    if not defn.computes_train_action or c.model != "detailed" or detailed.status not in USABLE:
        return None
    st = defn.structure
    structure = _structure(c.T_eq, c.w_s, st.k_hy, st.k_hmax, st.hysteresis, st.damping)
    t0 = time.perf_counter()
    action = solver.alpha_star(
        structure,
        build_motion(defn, c, records),
        detailed.max_disp_m,
        alpha_max=defn.train_action.alpha_max,
        dt=defn.solver.dt,
    )
    return {**action.summary(), "alpha_compute_s": time.perf_counter() - t0}


def compute_case(
    defn: StudyDefinition,
    c: CaseCoords,
    records: Callable[[int], solver.Motion] | None = None,
    record: bool = False,
) -> solver.Result:
    """Run one case (a solver.Result, or a DetailedResult for the detailed model);
    ``record=True`` keeps the time histories."""
    st = defn.structure
    structure = _structure(c.T_eq, c.w_s, st.k_hy, st.k_hmax, st.hysteresis, st.damping)
    motion = build_motion(defn, c, records)
    dt = defn.solver.dt
    if c.model == "simplified":
        return solver.run_simplified(structure, motion, dt=dt, record=record)
    if c.model == "detailed":
        return solver.run_detailed(
            structure,
            motion,
            vehicle=vehicle_for(defn),
            dt=dt,
            record=record,
            keep_on_track=defn.vehicle.keep_on_track,
        )
    raise ValueError(f"case: unknown model {c.model!r}")
