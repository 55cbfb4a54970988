"""calib_core/move_signs.py and the linear move-sign check against one refit per station.

Random rigs (4–12 circles, random pose), 3–12 stations with random moves (some along one
line, repeated or zero), noise 0–3 mm, unseen circles, some moves reversed, sometimes a
mirrored camera or centres that fit no rigid motion: the check's outcome must equal the
per-station refit's (tests/core/move_signs_cases.py) exactly, and the closed-form rms of every
reversed fit must lie within its bounds and within 1e-4 mm + 1e-6 of the refit's
(tests/core/test_signs_reference.py says why), or be flagged where the refit refuses.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.errors import CalibError
from calib_core.move_signs import reversed_fits
from calib_core.solve import StationObservation
from calib_core.transforms import rotation_from_rotvec

from .make_signs_reference import outcome
from .move_signs_cases import check_move_signs_refit, flipped, refit_flipped_rms

ATOL_MM, RTOL = 1e-4, 1e-6


def _session(seed, n, n_circles, noise, kind, flips, hide):
    rng = np.random.default_rng(seed)
    R = rotation_from_rotvec(rng.normal(size=3))
    T = rng.normal(size=3) * 50
    b = rng.uniform(-80, 80, (n_circles, 3)) * [1, 1, 0.05] + [300.0, 200.0, -400.0]
    p0 = np.array([300.0, 200.0, 0.0])
    if kind == "line":
        moves = np.outer(rng.uniform(-60, 60, n), rng.normal(size=3))
    else:
        moves = rng.uniform(-60, 60, (n, 3)) * [1, 1, 0.5]
    moves[0] = 0.0
    if kind == "repeats" and n > 3:
        moves[rng.integers(1, n)] = 0.0  # a station that did not move
        moves[n - 1] = moves[n - 2]
    stations = []
    for i in range(n):
        t = p0 + moves[i]
        c = (b - t - T) @ R + rng.normal(size=b.shape) * noise
        if kind == "mirrored":
            c = c * [-1.0, 1.0, 1.0]
        if kind == "garbage":
            c = rng.normal(size=b.shape) * 30
        if i and hide:
            c[rng.random(n_circles) < hide] = np.nan
        stations.append(StationObservation(f"S{i}", t, c))
    for i in sorted({f % n for f in flips} - {0}):
        stations = flipped(stations, i)
    return stations


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 12), n_circles=st.integers(4, 12),
       noise=st.sampled_from([0.0, 0.01, 0.3, 3.0]),
       kind=st.sampled_from(["plain", "plain", "plain", "line", "repeats", "mirrored",
                             "garbage"]),
       flips=st.lists(st.integers(1, 11), max_size=3), hide=st.sampled_from([0.0, 0.0, 0.5]))
def test_linear_check_equals_per_station_refit(seed, n, n_circles, noise, kind, flips, hide):
    stations = _session(seed, n, n_circles, noise, kind, flips, hide)
    from calib_core.systematics import check_move_signs

    assert outcome(check_move_signs, stations) == outcome(check_move_signs_refit, stations)
    try:
        _, per = refit_flipped_rms(stations)
    except CalibError:
        return  # the base fit refuses: both checks raised that (above)
    fits = reversed_fits(stations)
    for i, w in enumerate(per, start=1):
        if isinstance(w, str) or not math.isfinite(w):
            assert fits.maybe_one_direction[i] or not math.isfinite(fits.rms_mm[i]), (i, w)
            continue
        if fits.maybe_one_direction[i]:
            continue  # refit exactly by the check; the closed form need not be close
        assert math.isclose(fits.rms_mm[i], w, rel_tol=RTOL, abs_tol=ATOL_MM), (i, w)
        assert fits.lo_mm[i] <= w <= fits.hi_mm[i], (i, w, fits.lo_mm[i], fits.hi_mm[i])


def test_reversing_the_wrong_move_back_fits_exactly():
    """Ground truth: a noiseless session with S5's move recorded reversed. Reversing S5 again
    fits to rounding (closed form < 1e-5 mm, see tests/core/test_signs_reference.py); every
    other reversal leaves millimetres, and the check names S5."""
    from calib_core.systematics import check_move_signs

    from .move_signs_cases import _session, _tcps

    stations = flipped(_session(3, _tcps(np.random.default_rng(3), 12), cam=0, rob=0), 5)
    fits = reversed_fits(stations)
    assert fits.rms_mm[5] < 1e-5
    assert fits.lo_mm[5] == 0.0 <= fits.hi_mm[5] < 0.05  # bounds: 1e-8 of the sums
    others = np.delete(fits.rms_mm, [0, 5])
    assert others.min() > 1.0
    assert np.isnan(fits.rms_mm[0]) and not fits.maybe_one_direction.any()
    try:
        check_move_signs(stations)
    except CalibError as e:
        assert e.fields["station"] == "S5"
    else:
        raise AssertionError("S5 not named")
