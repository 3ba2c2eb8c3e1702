"""Bilinear SDOF against OpenSeesPy: Steel01 (b = 0.1), zeroLength, Newmark 1/2-1/4, Newton.

Same mass, initial stiffness, yield force, dashpot, step and Newmark parameters; peak
displacement within 0.5 % on 36 randomised cases (fixed seed), most of them yielding.
"""

from __future__ import annotations

import os

import numpy as np
import openseespy.opensees as ops  # a dev dependency: a missing library must fail, not skip
from opensees_reference import DT, peak_stepwise, quiet, random_cases

from solver import run_simplified

N_CASES = 36


def test_bilinear_matches_opensees():
    cases = random_cases(N_CASES)
    errors = []
    ductility = []
    with quiet():
        ops.logFile(os.devnull, "-noEcho")
        for s, m in cases:
            res = run_simplified(s, m, dt=DT)
            assert res.status == "ok"
            ref = peak_stepwise(ops, s, m.acc, DT)
            errors.append(res.max_disp_m / ref - 1.0)
            ductility.append(res.max_disp_m / s.d_y)
        ops.wipe()
    errors = np.abs(errors)
    ductility = np.array(ductility)
    assert np.sum(ductility > 1.0) >= 0.75 * N_CASES, ductility  # most cases yield
    assert np.max(ductility) > 5.0
    assert np.max(errors) < 0.005, (np.max(errors), int(np.argmax(errors)))
