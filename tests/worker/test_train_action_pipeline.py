"""The train action model through the pipeline (issue 13): every usable detailed case of a study
with both models stores its α* search (the keys of solver.TrainAction.summary()), equal to a
direct call; a study with one model computes none, and asking for it with one model is refused
at the edge."""

from __future__ import annotations

import pytest
from sqlalchemy import select

import solver
from service.settings import get_settings
from service.store import db, studies
from service.store.models import Case, ResultRow
from service.study.schema import DefinitionError, parse_definition
from worker import local

BOTH = {
    "name": "train-action",
    "models": ["simplified", "detailed"],
    "structure": {"T_eq": [0.5, 1.5], "w_s": [18, 350]},
    "suites": {"sine": {"periods": [0.5, 1.3], "amplitudes_gal": [200], "cycles": 3,
                        "free_vibration_s": 1.0}},
    "vehicle": {"keep_on_track": True},
}  # fmt: skip


def _stored(url: str, sid: int) -> list[tuple[Case, ResultRow]]:
    with db.session_factory(url)() as s:
        rows = s.execute(
            select(Case, ResultRow).join(ResultRow, ResultRow.case_id == Case.id)
            .where(Case.study_id == sid).order_by(Case.idx)
        ).all()  # fmt: skip
        return [(c, r) for c, r in rows]


def test_detailed_cases_store_their_alpha_star(rq_env, sqlite_url):
    defn = parse_definition(BOTH)
    assert defn.computes_train_action
    with db.session_factory(sqlite_url)() as s:
        sid = studies.create_study(s, get_settings().local_owner, defn).id
    assert local.run_local(sid, db_url=sqlite_url, inline=True).status == "done"
    rows = _stored(sqlite_url, sid)
    detailed = [(c, r) for c, r in rows if c.model == "detailed"]
    assert len(detailed) == 8
    for c, r in rows:
        if c.model == "simplified" or r.status not in ("ok", "wheel_unloaded"):
            assert "alpha_status" not in r.summary
            continue
        assert r.summary["alpha_status"] in ("one_root", "several_roots", "no_root")
        assert r.summary["alpha_compute_s"] > 0
        st = solver.Structure(c.T_eq, c.w_s)
        m = solver.Motion.sine(c.period_s, c.amplitude_gal, cycles=3, free_vibration=1.0)
        direct = solver.alpha_star(st, m, r.max_disp_m, alpha_max=2.0)
        assert r.summary["alpha_star"] == direct.alpha_star  # deterministic, as stored
        assert r.summary["alpha_grid_ratio"] == pytest.approx(list(direct.grid_ratio), nan_ok=True)


def test_one_model_computes_none_and_cannot_ask_for_it(rq_env, sqlite_url):
    defn = parse_definition({**BOTH, "models": ["detailed"]})
    assert not defn.computes_train_action
    with db.session_factory(sqlite_url)() as s:
        sid = studies.create_study(s, get_settings().local_owner, defn).id
    local.run_local(sid, db_url=sqlite_url, inline=True)
    assert all("alpha_status" not in r.summary for _, r in _stored(sqlite_url, sid))
    with pytest.raises(DefinitionError, match="train_action.enabled: .*both"):
        parse_definition({**BOTH, "models": ["detailed"], "train_action": {"enabled": True}})
    off = parse_definition({**BOTH, "train_action": {"enabled": False}})
    assert not off.computes_train_action and off.hash() != parse_definition(BOTH).hash()
