"""The result row of a solver result (service.store.results.result_values): the summary's peaks
as plain-typed columns, the rest of the summary as JSON text, non-finite values as NULL, and the
whole summary back from a stored row (full_summary)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import solver
from service.store.results import RESULT_COLUMNS, full_summary, result_values


def result_row(*args: object) -> dict[str, object]:
    """:func:`result_values` by column name, the JSON summary parsed."""
    row = dict(zip(RESULT_COLUMNS, result_values(*args), strict=True))  # type: ignore[arg-type]
    row["summary"] = json.loads(str(row["summary"]))
    return row


class _Summary:
    def __init__(self, **d: object) -> None:
        self.d = d

    def summary(self) -> dict[str, object]:
        return dict(self.d)


class _Stored:
    """A stored row as full_summary reads it: ResultRow's attribute names."""

    def __init__(self, row: dict[str, object]) -> None:
        names = {"max_force_n": "max_force_N", "max_flange_force_n": "max_flange_force_N",
                 "max_creep_force_n": "max_creep_force_N"}  # fmt: skip
        for k, v in row.items():
            setattr(self, names.get(k, k), v)


@pytest.mark.parametrize(("T_eq", "amp", "period"), [(0.5, 50.0, 0.3), (1.5, 1000.0, 1.4)])
def test_row_of_a_simplified_result_gives_its_summary_back(T_eq, amp, period):
    res = solver.run_simplified(solver.Structure(T_eq, 100.0), solver.Motion.sine(period, amp))
    row = result_row(7, 3, res, 0.25, 0.2, "v1")
    assert (row["case_id"], row["study_id"], row["railquake_version"]) == (7, 3, "v1")
    assert row["max_disp_m"] == res.max_disp_m and row["max_force_n"] == res.max_force_N
    assert row["status"] == res.status and row["wheel_unloaded"] is False
    assert full_summary(_Stored(row)) == res.summary()
    raw = result_values(7, 3, res, 0.25, 0.2, "v1")[RESULT_COLUMNS.index("summary")]
    assert isinstance(raw, str) and json.loads(raw) == row["summary"]  # JSON text as stored


def test_non_finite_values_become_null_and_stay_in_the_summary():
    res = solver.Result(
        max_disp_m=math.nan, residual_disp_m=math.inf, max_abs_acc_m_s2=1.5, status="diverged",
        n_steps=12, dt=0.01, max_force_N=-math.inf, newton_iterations=40,
        energy={"input": 1.0, "error": math.nan},
    )  # fmt: skip
    row = result_row(1, 1, res, 0.0, None, "v")
    assert row["max_disp_m"] == 0.0 and row["residual_disp_m"] is None
    assert row["max_force_n"] is None
    assert row["summary"] == {
        "max_disp_m": None,
        "residual_disp_m": None,
        "max_force_N": None,
        "energy_input": 1.0,
        "energy_error": None,
    }


def test_columns_have_plain_types_and_counts_are_whole():
    """numpy scalars become plain float and int, a numpy NaN NULL like a float one, and a
    fractional count is refused."""
    row = result_row(
        1, 2, _Summary(max_disp_m=np.float64("nan"), max_force_N=np.float32(2.5),
                       n_steps=np.int64(7), newton_iterations=9.0, energy_x=np.float32(1.5)),
        0.5, None, "v",
    )  # fmt: skip
    assert row["max_disp_m"] == 0.0 and row["max_force_n"] == 2.5
    assert type(row["max_force_n"]) is float
    assert (row["n_steps"], row["newton_iterations"]) == (7, 9)
    assert type(row["n_steps"]) is int and type(row["newton_iterations"]) is int
    assert row["summary"] == {"max_disp_m": None, "energy_x": 1.5}
    assert type(row["summary"]["energy_x"]) is float
    with pytest.raises(ValueError, match="not a whole number"):
        result_values(1, 2, _Summary(n_steps=6000.5), 0.5, None, "v")


def test_unloaded_wheels_are_flagged():
    for summary in ({"status": "wheel_unloaded"}, {"min_wheel_load_ratio": 0.0},
                    {"unloaded_time_s": 1.2}, {"wheel_unloaded": True}):  # fmt: skip
        assert result_row(1, 1, _Summary(max_disp_m=0.1, **summary), 0, 0, "v")["wheel_unloaded"]
    assert not result_row(1, 1, _Summary(min_wheel_load_ratio=0.2), 0, 0, "v")["wheel_unloaded"]
