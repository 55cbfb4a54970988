"""Step 2 says what it said before the speed work of issue 10 point 5.

tests/core/step2_reference.json holds inputs and outputs written by the code of commit 7646466
(before that work) with tests/core/make_step2_reference.py: for rendered ``real`` sessions of
3, 5, 14 and 14 stations and a synthetic one of 50, clean and with one gross mistake each
(clouds in metres, stations that saw the PX move, a sign-flipped move, two TCPs swapped), the
outputs of ``check_protocol``, ``check_move_signs``, ``estimate_systematics``, the consistency
analysis and the whole of ``solve_analyses`` (default options; both corrections on the clean
sessions): which error with which code and params, every finding, sentence and number.

Tolerance: strings, codes, flags and counts exactly; numbers 2e-7 absolute plus 1e-6 relative
(mm, deg, ppm or dimensionless), the tolerance of tests/core/test_solve_reference.py, whose
reasoning (BLAS kernels move the solver's last digits by up to 5e-8) holds here too: step 2 ends
with that solve.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from .make_step2_reference import outputs

CASES = json.loads(Path(__file__).with_name("step2_reference.json").read_text())
ATOL = 2e-7
RTOL = 1e-6


def assert_same(got, want, path="") -> None:
    """Recursive equality: numbers within ATOL + RTOL·|want|, everything else exactly."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), (path, got, want)
        for k in want:
            assert_same(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), (path, got, want)
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_same(g, w, f"{path}[{i}]")
    elif isinstance(want, float) or (isinstance(want, int) and isinstance(got, float)
                                     and not isinstance(want, bool)):
        assert isinstance(got, int | float) and not isinstance(got, bool), (path, got, want)
        assert math.isclose(got, want, rel_tol=RTOL, abs_tol=ATOL), (path, got, want)
    else:
        assert got == want, (path, got, want)


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_step2_unchanged(case):
    assert_same(outputs(case), case["outputs"])


def test_reference_covers_each_protocol_error():
    """The reference exercises both protocol errors and the sign check, not only clean data."""
    codes = {o[k].get("message_code") for c in CASES for o in c["outputs"].values()
             for k in ("check_protocol", "check_move_signs") if o[k] is not None}
    assert {"err_units_move_ratio_metres", "err_moves_same_way",
            "err_move_sign_recorded"} <= codes
