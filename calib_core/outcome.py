"""A solved outcome as stored data: the result and verification dicts back into their types.

The service stores ``SolveResult.to_dict()`` and ``VerificationResult.to_dict()`` as JSON when it
solves and verifies; exports, reports and ``/transform`` read those back here instead of solving
again, so what the integrator downloads is what the server applies. JSON keeps every finite
float exactly (shortest repr round trip); NaN/inf are stored as null and come back as NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from datetime import datetime
from typing import Any

import numpy as np

from .errors import InvalidInputError
from .pipeline import CalibrationOutcome, StationAnalysis
from .session import Session
from .solve import Diagnostic, SolveResult, TouchResidual
from .verify import VerificationPoint, VerificationResult


def _arr(v, shape: tuple[int, ...]) -> np.ndarray:
    a = np.array([np.nan if x is None else x for x in np.ravel(np.asarray(v, dtype=object))],
                 dtype=float)
    return a.reshape(shape)


def _float(v) -> float:
    return float("nan") if v is None else float(v)


def result_from_dict(d: dict[str, Any]) -> SolveResult:
    """The :class:`SolveResult` of ``SolveResult.to_dict()`` (as stored: NaN may be None).

    Raises
    ------
    InvalidInputError
        A dict without the result's fields (not a stored solve result).
    """
    try:
        diags = []
        for g in d.get("diagnostics", []):
            extra = {k: v for k, v in g.items()
                     if k not in ("code", "severity", "message", "value")}
            value = g.get("value")
            diags.append(Diagnostic(g["code"], g["severity"], g["message"],
                                    None if value is None else float(value), extra))
        result = SolveResult(
            method=d["method"],
            cam2tool=_arr(d["cam2tool"], (4, 4)),
            rotation_sigma_deg=_arr(d["rotation_sigma_deg"], (3,)),
            translation_sigma_mm=_arr(d["translation_sigma_mm"], (3,)),
            touch_residuals=[TouchResidual(t["label"], int(t["index"]),
                                           _arr(t["residual_mm"], (3,)), float(t["weight"]))
                             for t in d["touch_residuals"]],
            camera_rms_mm=_float(d["camera_rms_mm"]),
            stations_used=list(d["stations_used"]),
            diagnostics=diags,
            warnings=list(d.get("warnings", [])),
            options=dict(d.get("options") or {}),
            noise=d.get("noise"),  # absent in records from before the noise model
        )
    except (KeyError, TypeError, ValueError) as e:
        raise InvalidInputError(message_code="err_stored_solve",
                                params={"detail": f"{type(e).__name__}: {e}"},
                                hint_code="hint_solve_again") from None
    # fields a newer SolveResult may carry beyond these (kept when the dict has them)
    known = {"method", "cam2tool", "rotation_sigma_deg", "translation_sigma_mm",
             "touch_residuals", "camera_rms_mm", "stations_used", "diagnostics", "warnings",
             "options"}
    for f in fields(SolveResult):
        if f.name not in known and f.name in d and not isinstance(d[f.name], dict | list):
            setattr(result, f.name, d[f.name])
    return result


def verification_from_dict(d: dict[str, Any] | None) -> VerificationResult | None:
    """The :class:`VerificationResult` of ``VerificationResult.to_dict()``, or None."""
    if not d or not d.get("points"):
        return None
    try:
        pts = [VerificationPoint(p["station"], p["corner"], int(p["index"]),
                                 _arr(p["error_mm"], (3,))) for p in d["points"]]
        return VerificationResult(pts, float(d["tolerance_mm"]))
    except (KeyError, TypeError, ValueError) as e:
        raise InvalidInputError(message_code="err_stored_verification",
                                params={"detail": f"{type(e).__name__}: {e}"},
                                hint_code="hint_verify_again") from None


def stored_outcome(
    result: dict[str, Any], verification: dict[str, Any] | None, *,
    stations: list[StationAnalysis] | None = None,
    verification_stations: list[StationAnalysis] | None = None,
) -> CalibrationOutcome:
    """A :class:`CalibrationOutcome` from a stored result (and verification) dict.

    The numbers are the stored ones; ``stations`` / ``verification_stations`` (analyses, for a
    report's thumbnails and warnings) are optional. ``touch_checks`` and ``timings_ms`` come
    from the dict when it has them (the service stores them beside the result).
    """
    r = result_from_dict(result)
    opts = r.options.get("solve_options") or {}
    return CalibrationOutcome(
        result=r,
        stations=list(stations or []),
        verification=verification_from_dict(verification),
        verification_stations=list(verification_stations or []),
        touch_checks=list(result.get("touch_checks") or []),
        lift=str(r.options.get("lift") or opts.get("lift") or ""),
        timings_ms=dict(result.get("timings_ms") or {}),
    )


@dataclass
class StoredCalibration:
    """A solved calibration as stored, ready to export or report without solving again.

    ``session`` gives board and meta (robot_id, camera_id, operator; captures only when a
    report needs the images); ``solved_at`` (UTC) dates the exports, so the same calibration
    exports byte-identically every time; ``accepted_at`` (UTC, None while not accepted) dates
    the report (HTML and PDF) of an accepted calibration, else the solve does.
    """

    outcome: CalibrationOutcome
    session: Session | None  # None: an old record that no longer names its board
    solved_at: datetime | None
    accepted_at: datetime | None = None

    @property
    def report_date(self) -> datetime | None:
        """The report's date: acceptance, else the solve (never the time of the download)."""
        return self.accepted_at or self.solved_at
