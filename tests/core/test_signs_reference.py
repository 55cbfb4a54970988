"""The move-sign check says what the per-station refit said (tests/core/signs_reference.json).

The reference was written at 7a44b5c, before the check was made linear, by
tests/core/make_signs_reference.py on the simulated cases of tests/core/move_signs_cases.py
(3…200 stations; flips, mirrors, noise 0–2 mm, unseen circles, moves along one line, no moves).

Tolerance: the outcome (None or the error: code, message_code, params with the named station
and the factor, English message and hint) exactly; the closed-form rms with each station's move
reversed within 1e-4 mm + 1e-6 relative of the refit's, and inside its own bounds. The closed
form subtracts sums of squared displacements (~n·(60 mm)²); their rounding (~1e-15 of them)
leaves about √1e-15 · 60 mm ≈ 2e-6 mm on a perfect fit (measured at most 2.8e-6 mm here).
1e-4 mm is 1/5000 of the 0.5 mm where the check starts; the decision is taken on exact refits.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from calib_core.errors import CalibError
from calib_core.move_signs import reversed_fits
from calib_core.systematics import check_move_signs

from .make_signs_reference import outcome
from .move_signs_cases import cases, digest

REFERENCE = json.loads(Path(__file__).with_name("signs_reference.json").read_text())
CASES = dict(cases())
ATOL_MM = 1e-4
RTOL = 1e-6


@pytest.mark.parametrize("ref", REFERENCE, ids=[r["name"] for r in REFERENCE])
def test_move_signs_unchanged(ref):
    stations = CASES[ref["name"]]
    assert digest(stations) == ref["digest"], "the simulated inputs changed: not the same case"
    assert outcome(check_move_signs, stations) == ref["outcome"]
    want = ref["numbers"]
    if "error" in want:  # the base fit raises: so does the check (above)
        assert ref["outcome"]["message_code"] == want["error"]
        return
    fits = reversed_fits(stations)
    for i, w in enumerate(want["flipped_mm"], start=1):
        if isinstance(w, str):  # the refit raised (or was not finite): flagged for a refit
            assert fits.maybe_one_direction[i] or not math.isfinite(fits.rms_mm[i]), (i, w)
            continue
        assert math.isclose(fits.rms_mm[i], w, rel_tol=RTOL, abs_tol=ATOL_MM), (i, w)
        assert fits.lo_mm[i] <= w <= fits.hi_mm[i], (i, w, fits.lo_mm[i], fits.hi_mm[i])


def test_reference_covers_the_outcomes():
    """Named stations, silence on a bad fit, and the one-direction refusal are all pinned."""
    codes = [(r["outcome"] or {}).get("message_code") for r in REFERENCE]
    assert codes.count("err_move_sign_recorded") >= 40
    assert codes.count(None) >= 40
    assert "err_solve_one_direction" in codes
    # ... also where only a reversed refit refuses (the base fit does not)
    assert any((r["outcome"] or {}).get("message_code") == "err_solve_one_direction"
               and "base_mm" in r["numbers"] for r in REFERENCE)
    assert max(r["stations"] for r in REFERENCE) == 200
    bad_fit_silent = [r for r in REFERENCE if r["outcome"] is None
                      and isinstance(r["numbers"].get("base_mm"), float)
                      and r["numbers"]["base_mm"] >= 0.5]
    assert len(bad_fit_silent) >= 20  # the check ran and named no one


def test_names_the_flipped_station_of_the_case():
    """Spot check that the reference is not vacuous: 200 stations, the last one flipped."""
    stations = CASES["200 flipped last"]
    with pytest.raises(CalibError) as e:
        check_move_signs(stations)
    assert e.value.fields["station"] == stations[-1].name
    assert np.isfinite(float(e.value.params["factor"]))
