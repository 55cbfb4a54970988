"""Session → detection → lifting → solve → verification, with per-step checks.

This is the one place that strings the core's steps together, as three whole steps that the CLI
and the web service both call: :func:`analyse_stations` (detect + lift every station),
:func:`solve_analyses` (checks, systematics, corrections, solve, diagnostics) and
:func:`verify_analyses` (paper eq. 21 through the run-time map); :func:`calibrate` runs all
three. The service adds only state, caching, the time limit and persistence.
Frames: centres_cam in the camera frame (mm), TCPs and touches in the base frame (mm).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from .board import Board
from .consistency import check_consistency
from .detect import Detection, detect_grid
from .diagnostics import (
    board_rigidity,
    check_touches,
    mark_reported_touches,
    solve_diagnostics,
    touch_check_findings,
)
from .errors import DegenerateDataError, InvalidInputError
from .lift import LIFT_METHODS, LiftMethod, fit_board_model, lift_centres
from .messages import sentence as _sentence
from .messages import untranslated
from .options import SolveOptions
from .session import Session, Station, Touch
from .solve import (
    Diagnostic,
    Method,
    NoiseModel,
    SolveResult,
    StationObservation,
    TouchObservation,
    solve,
)
from .systematics import (
    Corrections,
    Systematics,
    check_move_signs,
    check_protocol,
    estimate_axis_matrix,
    estimate_systematics,
    significant_axis_matrix,
)
from .verify import DEFAULT_TOLERANCE_MM, VerificationResult, verify

MIN_VALID_FRACTION = 0.5

__all__ = [
    "CalibrationOutcome",
    "StationAnalysis",
    "analyse_station",
    "analyse_stations",
    "calibrate",
    "check_touches",
    "noise_from_meta",
    "solve_analyses",
    "touch_observations",
    "verify_analyses",
]


@dataclass
class StationAnalysis:
    """What one capture gave: detection, lifted centres (N, 3) camera mm (NaN = missing)."""

    name: str
    tcp: np.ndarray
    detection: Detection
    centres_cam: np.ndarray
    lift: str
    valid_fraction: float  # valid cloud points inside the board's outline in the image
    warnings: list[str] = field(default_factory=list)
    rigidity: dict[str, Any] | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    warning_items: list[dict[str, Any]] = field(default_factory=list)  # warnings as sentences

    @property
    def circles_found(self) -> int:
        return int(np.all(np.isfinite(self.centres_cam), axis=1).sum())

    @property
    def usable(self) -> bool:
        return self.detection.found and self.circles_found >= 3

    def observation(self) -> StationObservation:
        return StationObservation(self.name, self.tcp, self.centres_cam)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "tcp": self.tcp.tolist(),
            "found": self.detection.found,
            "circles_found": self.circles_found,
            "circles_expected": int(len(self.centres_cam)),
            "valid_fraction": self.valid_fraction,
            "lift": self.lift,
            "detection": self.detection.to_dict(),
            "centres_cam": [[None if not np.isfinite(v) else float(v) for v in p]
                            for p in self.centres_cam],
            "warnings": self.warnings,
            "warning_items": self.warning_items,
            "rigidity": self.rigidity,
            "timings_ms": self.timings_ms,
        }


def _board_valid_fraction(cloud: np.ndarray, centres_px: np.ndarray) -> float:
    """Fraction of valid cloud points inside the convex hull of the detected centres."""
    H, W = cloud.shape[:2]
    mask = np.zeros((H, W), np.uint8)
    hull = cv2.convexHull(np.round(centres_px).astype(np.int32))
    cv2.fillConvexPoly(mask, hull, 1)
    inside = mask.astype(bool)
    if not inside.any():
        return 0.0
    return float(np.isfinite(cloud[inside]).all(axis=1).mean())


def analyse_station(
    station: Station, board: Board, *, lift: LiftMethod = "plane", fit_board: bool = False
) -> StationAnalysis:
    """Detect the grid in the station's image and lift its centres from the cloud.

    "Grid not found" is a result (``detection.found`` False with its reason), not an error.

    Raises
    ------
    InvalidInputError
        No image, or an unknown lift method.
    """
    if lift not in LIFT_METHODS:
        raise InvalidInputError(message_code="err_lift_method", params={"lift": repr(lift)},
                                hint_code="hint_lift_method", field="lift")
    if station.image is None:
        raise InvalidInputError(message_code="err_station_no_image",
                                params={"station": station.name},
                                hint_code="hint_station_no_image", station=station.name)
    t0 = time.perf_counter()
    det = detect_grid(station.image, board)
    t1 = time.perf_counter()
    nan = np.full((board.count, 3), np.nan)
    if not det.found:
        return StationAnalysis(
            station.name, station.tcp, det, nan, lift, 0.0,
            [f"grid not found: {det.reason}" + (f" — {det.hint}" if det.hint else "")],
            timings_ms={"detect": (t1 - t0) * 1e3},
        )
    lifted = lift_centres(station.cloud, det.centres_px, method=lift)
    t2 = time.perf_counter()
    items = []
    frac = _board_valid_fraction(station.cloud, det.centres_px)
    missing = int((~lifted.valid).sum())
    if missing:
        items.append(_sentence(
            "circles_without_3d",
            n=str(missing), total=str(board.count)))
    if frac < MIN_VALID_FRACTION:
        items.append(_sentence(
            "low_valid_fraction",
            percent=f"{frac:.0%}"))
    warnings = [w["message"] for w in items]
    rig = board_rigidity(lifted.points, board)  # of the measured centres, before any fit
    points = lifted.points
    if fit_board and lifted.valid.sum() >= 4:
        points, _ = fit_board_model(lifted.points, board.points_mm())
    return StationAnalysis(
        station.name, station.tcp, det, points, lift, frac, warnings, rig,
        {"detect": (t1 - t0) * 1e3, "lift": (t2 - t1) * 1e3}, items,
    )


def touch_observations(board: Board, touches: list[Touch]) -> list[TouchObservation]:
    return [
        TouchObservation(
            board.index(*t.circle), t.base, t.corner or f"({t.circle[0]}, {t.circle[1]})"
        )
        for t in touches
    ]


@dataclass
class CalibrationOutcome:
    """Solved (and, when the session has them, verified) calibration of one session."""

    result: SolveResult
    stations: list[StationAnalysis]
    verification: VerificationResult | None
    verification_stations: list[StationAnalysis]
    touch_checks: list[dict]
    lift: str
    timings_ms: dict[str, float]
    systematics: Systematics | None = None
    consistency: dict[str, Any] | None = None  # ConsistencyReport.to_dict() of the solve

    def to_dict(self) -> dict[str, Any]:
        r = self.result.to_dict()
        return {
            **r,
            "lift": self.lift,
            "stations": [s.to_dict() for s in self.stations],
            "verification": self.verification.to_dict() if self.verification else None,
            "verification_stations": [s.to_dict() for s in self.verification_stations],
            "touch_checks": self.touch_checks,
            "systematics": self.systematics.to_dict() if self.systematics else None,
            "consistency": self.consistency,
            "timings_ms": self.timings_ms,
        }

    def touch_check_findings(self) -> list[dict]:
        """Failed touch checks no solve finding already names (one finding per bad touch)."""
        return touch_check_findings(self.touch_checks, self.result.diagnostics)


#: session ``meta`` keys of the noise settings (1σ per axis, mm) and their accepted range
NOISE_SETTINGS = {"robot_repeatability_mm": "robot_mm", "touch_sigma_mm": "touch_mm"}
NOISE_SETTING_RANGE_MM = (1e-4, 5.0)


def noise_from_meta(meta: dict) -> NoiseModel:
    """The solver's noise prior from the session settings (defaults where absent).

    Raises
    ------
    InvalidInputError
        A setting that is not a number in [0.0001, 5] mm.
    """
    n = NoiseModel()
    lo, hi = NOISE_SETTING_RANGE_MM
    for key, attr in NOISE_SETTINGS.items():
        if meta.get(key) is None:
            continue
        try:
            v = float(meta[key])
        except (TypeError, ValueError):
            v = float("nan")
        if not lo <= v <= hi:
            raise InvalidInputError(
                field=key, message_code="err_noise_setting_range",
                params={"key": key, "lo": f"{lo:g}", "hi": f"{hi:g}", "value": repr(meta[key])},
                hint_code="hint_noise_setting")
        setattr(n, attr, v)
    return n


def analyse_stations(
    stations: list[Station], board: Board, options: SolveOptions, *,
    analyse: Callable[..., StationAnalysis] | None = None,
) -> list[StationAnalysis]:
    """Step 1: every station analysed with the options' lift and board fit, in order.

    ``analyse``: how one station is analysed, ``analyse(station, board, lift=, fit_board=)``
    (default :func:`analyse_station`; the web service passes its cached, time-limited analyzer).
    """
    fn = analyse or analyse_station
    return [fn(s, board, lift=options.lift, fit_board=options.fit_board) for s in stations]


def solve_analyses(
    session: Session, analyses: list[StationAnalysis], options: SolveOptions,
) -> tuple[SolveResult, Systematics]:
    """Step 2: the solve of analysed calibration stations and the session's touches.

    Returns the result (``options`` records ``corrections``, ``lift`` and ``solve_options``) and
    the systematic-error estimate.

    Raises
    ------
    DegenerateDataError
        A station whose grid was not found, too few stations, degenerate moves.
    InconsistentDataError
        Touches, moves and board disagree beyond the noise (calib_core.consistency): names the
        mistake and its fix, or says no single mistake explains it.
    """
    board = session.board
    bad = [a for a in analyses if not a.usable]
    if bad:
        a = bad[0]
        raise DegenerateDataError(
            message_code="err_station_grid_not_found",
            params={"station": a.name, "reason": _sentence(a.detection.reason_code,
                                                          **a.detection.reason_params)
                    if a.detection.reason_code else untranslated(a.detection.reason)},
            hint=a.detection.hint,
            hint_items=[_sentence(p["code"], **p["params"]) for p in a.detection.hint_parts],
            station=a.name,
        )
    touches = touch_observations(board, session.touches)
    observations = [a.observation() for a in analyses]
    noise = noise_from_meta(session.meta)
    # gross mistakes (names, swapped/flipped TCPs, units, mirrored camera) before any number
    consistency = check_consistency(board, touches, observations, noise=noise)
    consistency_item = _sentence(
        "data_consistent", mm=f"{consistency.worst_mm:.2f}",
        limit=f"{consistency.tolerance_mm:.2f}")
    check_protocol(observations)
    check_move_signs(observations)
    systematics = estimate_systematics(observations, board, robot_sigma_mm=noise.robot_mm)
    corr = Corrections()
    if options.correct_sensor_scale and np.isfinite(systematics.sensor_scale_ppm):
        corr.sensor_scale = 1.0 + systematics.sensor_scale_ppm * 1e-6
    if options.correct_axes:
        if not any(k == "XY" for k in systematics.gantry_squareness_deg):
            estimate_axis_matrix(observations)  # raises the specific "needs X and Y" error
        corr.axis_matrix, corr.applied = significant_axis_matrix(systematics)
    if corr.active:
        observations = corr.stations(observations)
        touches = corr.touches(touches)
    result = solve(observations, touches, method=options.method, noise=noise)
    result.options["corrections"] = corr.to_dict() if options.corrections else None
    for severity, said, code, params in systematics.sentences:
        value = params.get("ppm", params.get("deg"))
        result.diagnostics.append(Diagnostic(code, severity, said["message"], value, {
            **params, "message_code": said["code"], "params": said["params"]}))
    result.diagnostics.extend(solve_diagnostics(
        result, [a.observation() for a in analyses], board,
        rigidity=[a.rigidity for a in analyses], prior=noise))
    if consistency.checked:
        result.diagnostics.append(Diagnostic(
            "data_consistent", "info", consistency_item["message"], consistency.worst_mm,
            {"message_code": "data_consistent", "params": consistency_item["params"],
             "consistency": consistency.to_dict()}))
    result.options["lift"] = options.lift
    result.options["solve_options"] = options.to_dict()
    return result, systematics


def verify_analyses(
    result: SolveResult, board: Board, touches: list[Touch],
    analyses: list[StationAnalysis], *, tolerance_mm: float,
) -> VerificationResult | None:
    """Step 3: paper eq. 21 on the verification stations that found the grid (None if none).

    Raw camera points and reported TCPs go through ``result.camera_to_commanded()`` (equal to
    cam2tool without corrections), as ``/transform`` applies the calibration at run time, so
    the errors are in the controller's commanded axes.

    Raises
    ------
    DegenerateDataError
        No verification touch is seen at any usable verification station.
    """
    usable = [a for a in analyses if a.usable]
    if not usable or not touches:
        return None
    return verify(result.camera_to_commanded(), touch_observations(board, touches),
                  [a.observation() for a in usable], tolerance_mm=tolerance_mm)


def calibrate(
    session: Session,
    *,
    method: Method = "lsq",
    lift: LiftMethod = "plane",
    tolerance_mm: float | None = None,
    analyses: list[StationAnalysis] | None = None,
    correct_sensor_scale: bool = False,
    correct_axes: bool = False,
    fit_board: bool = False,
    options: SolveOptions | None = None,
) -> CalibrationOutcome:
    """Run the whole method on a session: analyse, solve, verify (the three steps above).

    ``options`` (or the keyword arguments it bundles) say how: ``correct_sensor_scale`` divides
    the camera-frame centres by the sensor scale estimated against the printed board;
    ``correct_axes`` maps TCPs and touches through the estimated gantry axis matrix (see
    :class:`calib_core.systematics.Corrections`); ``fit_board`` replaces each station's lifted
    centres by the rigid board model fitted to them. ``analyses`` may pass already analysed
    calibration stations (the web service caches them).

    Raises
    ------
    DegenerateDataError
        A calibration station whose grid was not found, too few stations, degenerate moves.
    """
    if options is None:
        options = SolveOptions(method=method, lift=lift,
                               correct_sensor_scale=correct_sensor_scale,
                               correct_axes=correct_axes, fit_board=fit_board)
    lift = options.lift
    t0 = time.perf_counter()
    board = session.board
    if tolerance_mm is None:
        tolerance_mm = float(session.meta.get("tolerance_mm", DEFAULT_TOLERANCE_MM))
    if analyses is None:
        analyses = analyse_stations(session.stations, board, options)
    t1 = time.perf_counter()
    result, systematics = solve_analyses(session, analyses, options)
    t2 = time.perf_counter()
    verification = None
    v_analyses: list[StationAnalysis] = []
    if session.verification_stations and session.verification_touches:
        v_analyses = analyse_stations(session.verification_stations, board, options)
        verification = verify_analyses(result, board, session.verification_touches, v_analyses,
                                       tolerance_mm=tolerance_mm)
    t3 = time.perf_counter()
    return CalibrationOutcome(
        result=result,
        stations=analyses,
        verification=verification,
        verification_stations=v_analyses,
        touch_checks=mark_reported_touches(check_touches(board, session.touches),
                                           result.diagnostics),
        lift=lift,
        systematics=systematics,
        consistency=next((d.extra["consistency"] for d in result.diagnostics
                          if d.code == "data_consistent"), None),
        timings_ms={
            "analyse_stations": (t1 - t0) * 1e3,
            "solve": (t2 - t1) * 1e3,
            "verification": (t3 - t2) * 1e3,
            "total": (t3 - t0) * 1e3,
        },
    )
