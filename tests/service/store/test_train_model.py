"""The train action model's reads (service.store.train_model) over a study planted with known α*
results (tests/train_model_planting.py; SQLite and PostgreSQL): the groups and their percentiles,
the recommended design α on hand-made ratio curves, no-root cases counted and never averaged in,
the α* maps, the error curves, the per-case table and its CSV, and the errors of a study that has
no train action model."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from train_model_planting import DEFINITION, plant

from service.store import db, export
from service.store.studies import NotFound
from service.store.train_model import (
    GroupSummary,
    NoTrainModel,
    TrainModel,
    level_of,
    structure_class,
    train_cases,
    train_model,
)

L1_ALPHA = [round(0.1 * k, 10) for k in range(1, 13)]  # (ground, T_eq, w_s) order
L1_BY_CLASS = {"light": [0.1, 0.4, 0.7, 1.0], "medium": [0.2, 0.5, 0.8, 1.1],
               "heavy": [0.3, 0.6, 0.9, 1.2]}  # fmt: skip

Planted = tuple[str, str, int]


@pytest.fixture
def planted(db_url: str) -> Iterator[Planted]:
    owner, sid, _ = plant(db_url)
    yield db_url, owner, sid
    db.dispose_engines()


def read(p: Planted, **kw: object) -> TrainModel:
    url, owner, sid = p
    with db.session_factory(url)() as s:
        return train_model(s, owner, sid, **kw)  # type: ignore[arg-type]


def group(tm: TrainModel, level: str, name: str = "all") -> GroupSummary:
    (g,) = [g for g in tm.groups if g.level == level and g.group == name]
    return g


def test_levels_and_classes() -> None:
    assert level_of("design:L1/G1", 0) == "L1"
    assert level_of("design:L2-I/G3", 0) == "L2-I"
    assert level_of("design:L2-II/G7", 0) == "L2-II"
    assert level_of("sine", 200.0) == "sine 200 gal" and level_of("sine", 50) == "sine 50 gal"
    assert level_of("record:12", 0) == "records"
    classes = [structure_class(w) for w in (18, 35, 50, 75, 100, 250, 299, 300, 350)]
    assert classes == ["light"] * 3 + ["medium"] * 4 + ["heavy"] * 2


def test_groups_counts_and_percentiles(planted: Planted) -> None:
    tm = read(planted)
    assert tm.levels == ["L1", "L2-I", "sine 200 gal"]
    assert tm.n_detailed == 36 and tm.n_with_alpha == 35
    assert tm.alpha_grid == [0.0, 0.3, 0.6, 1.0, 1.5, 2.0]
    assert tm.alpha_max == 2.0 and tm.conservative_share == 0.9
    assert [c.name for c in tm.structure_classes] == ["light", "medium", "heavy"]
    names = [(g.by, g.group) for g in tm.groups if g.level == "L1"]
    assert names == [("all", "all"), ("w_s", "light"), ("w_s", "medium"), ("w_s", "heavy"),
                     ("T_eq", "T_eq 0.5 s"), ("T_eq", "T_eq 1 s")]  # fmt: skip
    g = group(tm, "L1")
    assert (g.n_cases, g.n_one_root, g.n_several_roots, g.n_no_root, g.n_no_alpha) == (
        12, 12, 0, 0, 0,
    )  # fmt: skip
    p10, p50, p90 = np.percentile(L1_ALPHA, [10, 50, 90])
    assert (g.alpha_p10, g.alpha_median, g.alpha_p90) == pytest.approx((p10, p50, p90))
    ratio_1 = [1 + 0.2 * (1 - a) for a in L1_ALPHA]
    assert g.ratio_alpha_1_median == pytest.approx(np.median(ratio_1))
    assert g.ratio_alpha_0_3_median == pytest.approx(np.median([1 + 0.2 * (0.3 - a)
                                                                for a in L1_ALPHA]))  # fmt: skip
    assert g.ratio_alpha_0_median == pytest.approx(np.median([1 - 0.2 * a for a in L1_ALPHA]))
    for cls, alphas in L1_BY_CLASS.items():
        assert group(tm, "L1", cls).alpha_median == pytest.approx(np.median(alphas))
    t05 = group(tm, "L1", "T_eq 0.5 s")
    assert t05.T_eq == 0.5 and t05.alpha_median == pytest.approx(0.5)  # 0.1-0.3 and 0.7-0.9


def test_no_root_cases_are_counted_and_not_averaged_in(planted: Planted) -> None:
    tm = read(planted)
    g = group(tm, "L2-I")
    # 7 one root, 1 several (0.2 kept), 3 no root, 1 derailed detailed run without α*
    assert (g.n_cases, g.n_one_root, g.n_several_roots, g.n_no_root, g.n_no_alpha) == (
        12, 7, 1, 3, 1,
    )  # fmt: skip
    roots = [0.2, 0.4] + [0.5] * 6
    assert g.alpha_median == pytest.approx(np.median(roots))
    assert g.alpha_p10 == pytest.approx(np.percentile(roots, 10))
    light = group(tm, "L2-I", "light")  # no root (x2), several roots, derailed
    assert (light.n_no_root, light.n_several_roots, light.n_no_alpha) == (2, 1, 1)
    assert light.alpha_median == pytest.approx(0.2)  # only the kept root of the two-root case


def test_recommended_alpha_on_known_curves(planted: Planted) -> None:
    tm = read(planted)
    r = group(tm, "L1").recommended
    # 90 % of 12 cases: 11 conservative, from the 11th smallest α_c on
    assert r.alpha == pytest.approx(1.1, abs=1e-9) and r.reason is None
    assert r.share_at_alpha == pytest.approx(11 / 12) and r.n_cases == 12
    over = [0.2 * (1.1 - a) for a in L1_ALPHA]
    assert r.overestimate_median == pytest.approx(np.median(over))
    assert r.overestimate_p90 == pytest.approx(np.percentile(over, 90))
    for cls, alphas in L1_BY_CLASS.items():  # 90 % of 4 cases: all of them
        assert group(tm, "L1", cls).recommended.alpha == pytest.approx(max(alphas), abs=1e-9)
    assert group(tm, "L1", "T_eq 0.5 s").recommended.alpha == pytest.approx(0.9, abs=1e-9)
    sine = {c: group(tm, "sine 200 gal", c).recommended.alpha for c in ("light", "heavy")}
    assert sine == pytest.approx({"light": 0.3, "heavy": 0.9}, abs=1e-9)
    assert group(tm, "sine 200 gal", "light").recommended.overestimate_median == pytest.approx(
        0.0, abs=1e-9
    )
    # L2-I: two of its 11 curves never reach 1, so at most 9/11 = 82 % are conservative
    r2 = group(tm, "L2-I").recommended
    assert r2.alpha is None and r2.overestimate_median is None
    assert r2.share_at_alpha == pytest.approx(9 / 11) and r2.alpha_best == pytest.approx(0.5)
    assert r2.reason is not None and "90 %" in r2.reason and "11 cases" in r2.reason
    # a chosen share: half of L1 from its 6th α_c; 80 % of L2-I from α = 0.5
    half = read(planted, share=0.5)
    assert half.conservative_share == 0.5
    assert group(half, "L1").recommended.alpha == pytest.approx(0.6, abs=1e-9)
    assert group(read(planted, share=0.8), "L2-I").recommended.alpha == pytest.approx(0.5)
    with pytest.raises(ValueError, match="share"):
        read(planted, share=1.5)


def test_alpha_maps_and_error_curves(planted: Planted) -> None:
    tm = read(planted)
    maps = {m.level: m for m in tm.maps}
    m = maps["L1"]
    assert m.T_eq == [0.5, 1.0] and m.w_s == [18.0, 150.0, 350.0]
    # each cell: G1 and G2 of that structure, α_c k+1 and k+7 tenths
    assert m.alpha_median == [[pytest.approx(v) for v in row]
                              for row in ([0.4, 0.5, 0.6], [0.7, 0.8, 0.9])]  # fmt: skip
    assert m.n_cases == [[2, 2, 2], [2, 2, 2]]
    m2 = maps["L2-I"]
    assert m2.alpha_median[1][0] is None  # one case with no root, one derailed
    assert (m2.n_cases[1][0], m2.n_no_root[1][0]) == (1, 1)
    assert m2.alpha_median[0][0] == pytest.approx(0.2) and m2.n_no_root[0][0] == 1
    curves = {(c.level, c.structure_class): c for c in tm.curves}
    assert len(curves) == 9
    light = curves[("L1", "light")]
    assert light.alpha == tm.alpha_grid and light.n_cases == 4
    errs = np.array([[0.2 * (a - ac) for a in tm.alpha_grid] for ac in L1_BY_CLASS["light"]])
    assert light.error_median == pytest.approx(list(np.median(errs, axis=0)))
    assert light.error_p10 == pytest.approx(list(np.percentile(errs, 10, axis=0)))
    assert light.error_p90 == pytest.approx(list(np.percentile(errs, 90, axis=0)))
    # the simplified run that diverged at α = 2 is left out there, and said so
    assert curves[("L2-I", "medium")].n_points == [4, 4, 4, 4, 4, 3]
    assert curves[("L2-I", "light")].n_cases == 3  # the derailed case has no curve


def test_per_case_table_and_csv(planted: Planted, tmp_path: Path) -> None:
    url, owner, sid = planted
    with db.session_factory(url)() as s:
        cases = train_cases(s, owner, sid)
        assert read(planted, with_cases=True).cases == cases
        assert read(planted).cases == []
        files = export.export_csv(s, owner, sid, tmp_path)
    assert len(cases) == 36
    by = {(c.wave, c.T_eq, c.w_s): c for c in cases if c.wave != "sine"}
    two = by[("design:L2-I/G2", 0.5, 18.0)]
    assert (two.alpha_status, two.alpha_star, two.alpha_roots) == ("several_roots", 0.2,
                                                                   [0.2, 1.25])  # fmt: skip
    low = by[("design:L2-I/G1", 0.5, 18.0)]
    assert low.alpha_status == "no_root" and low.alpha_star is None
    assert low.alpha_nearest == 2.0 and low.alpha_residual == pytest.approx(-0.3)
    derailed = by[("design:L2-I/G2", 1.0, 18.0)]
    assert derailed.detailed_status == "derailed" and derailed.alpha_status is None
    one = by[("design:L1/G1", 0.5, 18.0)]
    assert (one.level, one.structure_class, one.alpha_star) == ("L1", "light", 0.1)
    assert one.ratio_alpha_1 == pytest.approx(1.18) and one.ratio_alpha_0 == pytest.approx(0.98)
    path = tmp_path / "train_model.csv"
    assert path in files
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 36 and tuple(rows[0]) == export.TRAIN_COLUMNS
    row = next(r for r in rows if int(r["case_id"]) == two.case_id)
    assert row["alpha_roots"] == "0.2;1.25" and row["alpha_status"] == "several_roots"
    row = next(r for r in rows if int(r["case_id"]) == derailed.case_id)
    assert row["alpha_status"] == "" and row["detailed_status"] == "derailed"


def test_a_study_without_the_train_action_model_is_an_error(db_url: str, tmp_path: Path) -> None:
    one = {**DEFINITION, "name": "one-model", "models": ["simplified"]}
    owner, sid, _ = plant(db_url, definition=one)
    with db.session_factory(db_url)() as s:
        with pytest.raises(NoTrainModel) as e:
            train_model(s, owner, sid)
        assert isinstance(e.value, ValueError)
        assert str(e.value) == (
            f"study {sid} has only the simplified model: the train action model needs both "
            "models (simplified and detailed)"
        )
        with pytest.raises(NoTrainModel, match="only the simplified model"):
            train_cases(s, owner, sid)
        files = export.export_csv(s, owner, sid, tmp_path / "one")
        assert not any(f.name == "train_model.csv" for f in files)
    owner2, sid2, _ = plant(db_url, with_alpha=False)
    with db.session_factory(db_url)() as s:
        with pytest.raises(NoTrainModel, match=rf"study {sid2} has no α\* stored: .*without α\*"):
            train_model(s, owner2, sid2)
        # another owner's study is not found, whatever it holds
        with pytest.raises(NotFound):
            train_model(s, owner, sid2)
    db.dispose_engines()
