"""The solver gives the numbers it gave before the speed work of issue 10.

tests/core/solve_reference.json holds inputs and results written by the solver of commit
9db773b (before the speed work) with tests/core/make_solve_reference.py: rendered ``real``
sessions (3, 5 and 14 stations; default noise, prior used as given, given camera σ, mismatched
prior, a 1 mm gross touch) and exact-model synthetic ones.

Tolerance: 2e-7 absolute (mm, deg, or dimensionless) plus 1e-6 relative. That commit's own
solver does not reproduce its numbers to 1e-9 on another BLAS kernel: under
``OPENBLAS_CORETYPE=Haswell``, ``Zen`` or ``Sandybridge`` (any CPU without AVX-512) they move by
up to 3.2e-8 mm in T, 7e-8 in a redundancy and 1.4e-6 relative in a touch weight, because the
last Gauss–Newton step works on the projected residual P·y, which is small against the
whitened rows (~1e5), so its rounding is amplified. A change of method (iterations, stopping
rules, weights) moves them by far more than this. The faster solver differs from the
reference by at most 5.1e-8 mm (this and four other kernels), within that same spread.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib_core.solve import solve

from .make_solve_reference import inputs_to_obs, noise_of, result_dict

CASES = json.loads(Path(__file__).with_name("solve_reference.json").read_text())
ATOL = 2e-7  # ≈ 4× the largest spread seen across BLAS kernels (old and new solver)
RTOL = 1e-6


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_solution_unchanged(case):
    stations, touches = inputs_to_obs(case)
    got = result_dict(solve(stations, touches, method="lsq", noise=noise_of(case["noise"])))
    want = case["result"]
    assert got["noise_source"] == want["noise_source"]
    assert [d[0] for d in got["diagnostics"]] == [d[0] for d in want["diagnostics"]]
    for key in ("cam2tool", "rotation_sigma_deg", "translation_sigma_mm", "camera_rms_mm",
                "touch_residuals_mm", "touch_weights", "noise_mm", "redundancy"):
        np.testing.assert_allclose(got[key], want[key], rtol=RTOL, atol=ATOL, err_msg=key)
    np.testing.assert_allclose([d[1] for d in got["diagnostics"]],
                               [d[1] for d in want["diagnostics"]], rtol=RTOL, atol=ATOL)
