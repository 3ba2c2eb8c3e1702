"""The batch's fast result rows equal the generic ones (``Result.summary()`` and ``json.dumps``).

``worker.batch`` builds the row of a plain solver.Result from its attributes and writes the JSON
summary with its own encoder; these tests check, column by column and byte for byte, that this
is what the generic path stores, for real simplified-model results and for edge cases
(non-finite values, other result kinds that must take the generic path).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import solver
from worker import batch as wb


def _both(result: solver.Result) -> tuple[tuple | None, tuple]:
    args = (7, 3, result, 0.25, 0.2, "v1", wb.dumps_summary, "stamp")
    fast = wb._fast_values(*args)
    ref = wb._generic_values(*args[:6], lambda d: json.dumps(d, allow_nan=False), "stamp")
    return fast, ref


def _same(a: tuple, b: tuple) -> bool:
    return len(a) == len(b) and all(
        (x is None and y is None)
        or (x is not None and y is not None and type(x) is type(y) and x == y)
        for x, y in zip(a, b, strict=True)
    )


@pytest.mark.parametrize(("T_eq", "amp", "period"), [(0.5, 50.0, 0.3), (1.5, 1000.0, 1.4)])
def test_fast_row_equals_generic_row_for_simplified_results(T_eq, amp, period):
    st = solver.Structure(T_eq, 100.0)
    res = solver.run_simplified(st, solver.Motion.sine(period, amp, cycles=2))
    fast, ref = _both(res)
    assert fast is not None, "a plain simplified result must take the fast path"
    assert _same(fast, ref), (fast, ref)
    # and what the non-driver path stores (the summary as a dict) is the same dict
    args = (7, 3, res, 0.25, 0.2, "v1", lambda d: d, "stamp")
    assert wb._fast_values(*args)[17] == wb._generic_values(*args)[17]


def test_fast_row_non_finite_values_become_null_and_stay_in_the_summary():
    res = solver.Result(
        max_disp_m=math.nan,
        residual_disp_m=math.inf,
        max_abs_acc_m_s2=1.5,
        status="diverged",
        n_steps=12,
        dt=0.01,
        max_force_N=-math.inf,
        newton_iterations=40,
        energy={"input": 1.0, "error": math.nan},
    )
    fast, ref = _both(res)
    assert fast is not None and _same(fast, ref), (fast, ref)
    assert fast[4] == 0.0 and fast[5] is None and fast[7] is None
    assert json.loads(fast[17]) == {
        "max_disp_m": None,
        "residual_disp_m": None,
        "max_force_N": None,
        "energy_input": 1.0,
        "energy_error": None,
    }


def test_numpy_energy_terms_are_written_as_plain_floats():
    """Energy terms that are numpy scalars leave the one-expression fast check for the checked
    path, which writes them as the floats json.dumps would."""
    res = solver.Result(
        max_disp_m=0.1, residual_disp_m=0.0, max_abs_acc_m_s2=1.0, status="ok", n_steps=3,
        dt=0.01, energy={"input": np.float64(2.5), "error": np.float64(1e-15)},
    )  # fmt: skip
    fast, ref = _both(res)
    assert fast is not None and _same(fast, ref), (fast, ref)
    assert fast[17] == '{"energy_input": 2.5, "energy_error": 1e-15}'


def test_other_results_take_the_generic_path():
    base = dict(max_disp_m=0.1, residual_disp_m=0.0, max_abs_acc_m_s2=1.0, status="ok",
                n_steps=3, dt=0.01)  # fmt: skip
    assert wb._fast_values(1, 1, solver.Result(**base, extra={"x": 1.0}), 0, 0, "v", str, 0) is None
    np_scalar = solver.Result(**{**base, "max_disp_m": np.float32(0.1)})
    assert wb._fast_values(1, 1, np_scalar, 0, 0, "v", str, 0) is None
    fast = wb._values(1, 1, np_scalar, 0.0, 0.0, "v", wb.dumps_summary, 0)
    ref = wb._generic_values(1, 1, np_scalar, 0.0, 0.0, "v", wb.dumps_summary, 0)
    assert _same(fast, ref)


class _Summary:
    def __init__(self, **d: object) -> None:
        self.d = d

    def summary(self) -> dict[str, object]:
        return dict(self.d)


def test_generic_rows_have_plain_column_types():
    """The generic path sends plain float and int (PostgreSQL's binary COPY takes nothing
    else), NULL for a numpy NaN as for a float one, and refuses a fractional count."""
    row = wb._generic_values(
        1, 2, _Summary(max_disp_m=np.float64("nan"), max_force_N=np.float32(2.5),
                       n_steps=np.int64(7), newton_iterations=9.0),
        0.5, None, "v", wb.dumps_summary, None,
    )  # fmt: skip
    cols = dict(zip(wb.RESULT_COLUMNS, row, strict=True))
    assert cols["max_disp_m"] == 0.0 and cols["max_force_n"] == 2.5
    assert type(cols["max_force_n"]) is float
    assert (cols["n_steps"], cols["newton_iterations"]) == (7, 9)
    assert type(cols["n_steps"]) is int and type(cols["newton_iterations"]) is int
    assert json.loads(cols["summary"]) == {"max_disp_m": None}
    with pytest.raises(ValueError, match="not a whole number"):
        wb._generic_values(1, 2, _Summary(n_steps=6000.5), 0.5, None, "v", str, None)


@pytest.mark.parametrize(
    "d",
    [
        {},
        {"a": 1.0, "b": None, "c": 3, "d": True, "e": False, "f": -0.0, "g": 1e-310},
        {"energy_input": 1451984.560311854, "energy_error": 5.107255409646388e-14},
        {"name": "design:L2-I/G3", "é": 2.5},
        {"nested": {"x": [1, 2]}, "n": np.int64(3).item()},
    ],
)
def test_dumps_summary_is_json_dumps(d):
    assert wb.dumps_summary(d) == json.dumps(d, allow_nan=False)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_dumps_summary_refuses_non_finite_like_json(bad):
    with pytest.raises(ValueError):
        wb.dumps_summary({"a": 1.0, "b": bad})


@pytest.mark.parametrize(
    "energy",
    [{}, {"input": 2.0, "50%": 1e-300, "é": -0.0}, {"input": 1e308, "kinetic": 1e308}],
)
def test_fast_row_energy_template_matches_json(energy):
    res = solver.Result(
        max_disp_m=0.01, residual_disp_m=0.0, max_abs_acc_m_s2=2.0, status="ok", n_steps=5,
        dt=0.01, max_force_N=3.0, newton_iterations=5, energy=energy,
    )  # fmt: skip
    fast, ref = _both(res)
    assert fast is not None and _same(fast, ref), (fast, ref)
