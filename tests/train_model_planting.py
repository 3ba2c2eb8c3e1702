"""A study with planted train action results (the ``alpha_*`` entries of issue 13) whose
summaries are known by hand, for the store, API and CLI tests of service.store.train_model.

Both models; T_eq 0.5 and 1.0 s; w_s 18 (light), 150 (medium) and 350 kN/m (heavy); design
motions L1 and L2-I on G1 and G2, and sines of 200 gal at 0.5 and 1.0 s: 36 detailed cases.
Every ratio curve is given on :data:`GRID` and is linear between its points, so the
interpolation of the recommendation is exact:

- L1: ``r(α) = 1 + 0.2 (α − α_c)`` with α_c = 0.1, 0.2, ..., 1.2 in (ground, T_eq, w_s) order:
  light 0.1/0.4/0.7/1.0, medium 0.2/0.5/0.8/1.1, heavy 0.3/0.6/0.9/1.2.
- L2-I: (G1, 0.5, 18) and (G1, 0.5, 150) never conservative (no root, below 1); (G1, 1.0, 18)
  always conservative (no root, above 1); (G2, 0.5, 18) two roots, 0.2 and 1.25 (0.2 kept);
  (G2, 1.0, 18) derailed (no α*); (G2, 0.5, 150) α_c = 0.4 with its simplified run diverged at
  α = 2; the other six α_c = 0.5.
- sine 200 gal: α_c = 0.3 light, 0.6 medium, 0.9 heavy.
"""

from __future__ import annotations

import secrets
from typing import Any

from sqlalchemy import select, update

from service.store import db, studies
from service.store.models import Case, Study
from service.store.results import insert_results, result_values
from service.study.schema import parse_definition

GRID = [0.0, 0.3, 0.6, 1.0, 1.5, 2.0]
DEFINITION: dict[str, Any] = {
    "name": "train-planted",
    "models": ["simplified", "detailed"],
    "structure": {"T_eq": [0.5, 1.0], "w_s": [18, 150, 350]},
    "suites": {
        "sine": {"periods": [0.5, 1.0], "amplitudes_gal": [200]},
        "design": {"levels": ["L1", "L2-I"], "grounds": ["G1", "G2"]},
    },
}


class Fake:
    """A solver result: ``summary()`` is what the store keeps."""

    def __init__(self, d: float, status: str = "ok", **extra: Any) -> None:
        self.d, self.status, self.extra = d, status, extra

    def summary(self) -> dict[str, Any]:
        return {"max_disp_m": self.d, "status": self.status, **self.extra}


def curve_entries(
    ratio: list[float | None], status: str, roots: list[float], nearest: float | None = None
) -> dict[str, Any]:
    """The ``alpha_*`` entries of a case from its ratio curve on :data:`GRID`."""
    star = roots[0] if roots else None
    at = dict(zip(GRID, ratio, strict=True))
    if star is not None:
        residual = 0.001
    else:
        assert nearest is not None
        residual = (at[nearest] or 1.0) - 1.0
    return {
        "alpha_star": star,
        "alpha_status": status,
        "alpha_roots": roots,
        "alpha_residual": residual,
        "alpha_nearest": star if star is not None else nearest,
        "alpha_grid": GRID,
        "alpha_grid_ratio": ratio,
        "ratio_alpha_1": at[1.0],
        "ratio_alpha_0_3": at[0.3],
        "ratio_alpha_0": at[0.0],
        "alpha_runs": 14,
    }


def linear(alpha_c: float) -> dict[str, Any]:
    """One root at ``alpha_c``: ratio 1 + 0.2 (α − alpha_c)."""
    return curve_entries([1 + 0.2 * (a - alpha_c) for a in GRID], "one_root", [alpha_c])


def _l2(T: float, w: float, ground: str) -> tuple[str, dict[str, Any]]:
    """(detailed status, α entries) of an L2-I case."""
    special: dict[tuple[str, float, float], dict[str, Any]] = {
        ("G1", 0.5, 18.0): curve_entries([0.5 + 0.1 * a for a in GRID], "no_root", [], 2.0),
        ("G1", 0.5, 150.0): curve_entries([0.6 + 0.1 * a for a in GRID], "no_root", [], 2.0),
        ("G1", 1.0, 18.0): curve_entries([1.2 + 0.1 * a for a in GRID], "no_root", [], 0.0),
        ("G2", 0.5, 18.0): curve_entries(
            [0.9, 1.05, 1.1, 1.05, 0.95, 0.9], "several_roots", [0.2, 1.25]
        ),
        ("G2", 0.5, 150.0): {
            **linear(0.4),
            "alpha_grid_ratio": [*linear(0.4)["alpha_grid_ratio"][:-1], None],
        },
    }
    if (ground, T, w) == ("G2", 1.0, 18.0):
        return "derailed", {}
    return "ok", special.get((ground, T, w), linear(0.5))


SINE_ALPHA = {18.0: 0.3, 150.0: 0.6, 350.0: 0.9}


def planted_entries(cases: list[Case]) -> dict[int, tuple[str, dict[str, Any]]]:
    """case id -> (detailed status, α entries) for the detailed cases of the planted study."""
    out: dict[int, tuple[str, dict[str, Any]]] = {}
    l1 = sorted(
        (c for c in cases if c.model == "detailed" and c.wave.startswith("design:L1/")),
        key=lambda c: (c.wave, c.T_eq, c.w_s),
    )
    for k, c in enumerate(l1):
        out[c.id] = ("ok", linear(round(0.1 * (k + 1), 10)))
    for c in cases:
        if c.model != "detailed" or c.id in out:
            continue
        if c.wave.startswith("design:L2-I/"):
            out[c.id] = _l2(c.T_eq, c.w_s, c.wave.split("/")[1])
        elif c.wave == "sine":
            out[c.id] = ("ok", linear(SINE_ALPHA[c.w_s]))
    return out


def plant(
    url: str,
    owner: str | None = None,
    definition: dict[str, Any] | None = None,
    with_alpha: bool = True,
) -> tuple[str, int, dict[int, Case]]:
    """Store the planted study (or ``definition``) of ``owner`` with every result, marked
    done; ``with_alpha=False`` leaves the α entries out. Return (owner, study id, cases)."""
    owner = owner or f"t-{secrets.token_hex(4)}"
    defn = parse_definition(definition or DEFINITION)
    with db.session_factory(url)() as s:
        study = studies.create_study(s, owner, defn)
        cases = list(s.scalars(select(Case).where(Case.study_id == study.id).order_by(Case.idx)))
        entries = planted_entries(cases) if with_alpha else {}
        rows = []
        for c in cases:
            status, extra = entries.get(c.id, ("ok", {}))
            peak = 0.01 * c.T_eq + 1e-4 * c.w_s + (0.002 if c.model == "detailed" else 0.0)
            rows.append(result_values(c.id, study.id, Fake(peak, status, **extra), 0.01))
        insert_results(s, study.id, rows)
        studies.mark_done_if_complete(s, study.id)
        s.execute(update(Study).where(Study.id == study.id).values(status="done"))
        s.commit()
        return owner, study.id, {c.id: c for c in cases}
