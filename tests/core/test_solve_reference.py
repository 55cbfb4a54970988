"""The solver gives the numbers it gave before the speed work of issue 10 (to 1e-9).

tests/core/solve_reference.json holds inputs and results written by the solver of commit
9db773b (before the speed work) with tests/core/make_solve_reference.py: rendered ``real``
sessions (3, 5 and 14 stations; default noise, prior used as given, given camera σ, mismatched
prior, a 1 mm gross touch) and exact-model synthetic ones.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib_core.solve import solve

from .make_solve_reference import inputs_to_obs, noise_of, result_dict

CASES = json.loads(Path(__file__).with_name("solve_reference.json").read_text())
TOL = 1e-9


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_solution_unchanged(case):
    stations, touches = inputs_to_obs(case)
    got = result_dict(solve(stations, touches, method="lsq", noise=noise_of(case["noise"])))
    want = case["result"]
    assert got["noise_source"] == want["noise_source"]
    assert [d[0] for d in got["diagnostics"]] == [d[0] for d in want["diagnostics"]]
    for key in ("cam2tool", "rotation_sigma_deg", "translation_sigma_mm", "camera_rms_mm",
                "touch_residuals_mm", "touch_weights", "noise_mm", "redundancy"):
        np.testing.assert_allclose(got[key], want[key], rtol=TOL, atol=TOL, err_msg=key)
    np.testing.assert_allclose([d[1] for d in got["diagnostics"]],
                               [d[1] for d in want["diagnostics"]], rtol=TOL, atol=TOL)
