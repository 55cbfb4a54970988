"""One verdict per wizard step, computed from what the session holds (no new measurement).

- touches: the threshold of the touch check, which is the solve's bad-touch threshold
  (calib_core.diagnostics.TOUCH_TOLERANCE_MM), so a corner the check passes is not named by the
  solve for its size alone;
- solve: the expected 1σ error at the working distance (calib_core.expected_error) against the
  session's tolerance: PASS when twice that (≈95 % of points) is within the tolerance, WARN
  otherwise — the verification with a moved board is still what decides.
"""

from __future__ import annotations

from calib_core.diagnostics import TOUCH_TOLERANCE_MM
from calib_core.expected_error import expected_error_mm, working_distance_mm
from calib_core.verify import DEFAULT_TOLERANCE_MM

#: PASS when this many expected (1σ) errors fit in the tolerance
SOLVE_SIGMAS = 2.0


def touch_tolerance_mm() -> float:
    return TOUCH_TOLERANCE_MM


def solve_verdict(rec) -> dict | None:
    """``{"expected_error_mm", "working_distance_mm", "tolerance_mm", "sigmas", "verdict"}``
    for the session's result, or None without a result (or without its 1σ)."""
    r = rec.result
    if not r or r.get("rotation_sigma_deg") is None or r.get("translation_sigma_mm") is None:
        return None
    used = set(r.get("stations_used") or [])
    cams = [s.summary.get("centres_cam") for n, s in rec.stations.items()
            if not s.stale and (not used or n in used)]
    cams = [[[float("nan") if v is None else v for v in p] for p in c] for c in cams if c]
    d = working_distance_mm(cams)
    if d is None:
        return None
    try:
        e = expected_error_mm(r["cam2tool"], r["rotation_sigma_deg"], r["translation_sigma_mm"],
                              d)
    except (TypeError, ValueError):  # a sigma not reported (None inside): no verdict
        return None
    tol = float(rec.setup.get("tolerance_mm", DEFAULT_TOLERANCE_MM))
    return {"expected_error_mm": e, "working_distance_mm": d, "tolerance_mm": tol,
            "sigmas": SOLVE_SIGMAS, "verdict": "pass" if SOLVE_SIGMAS * e <= tol else "warn"}
