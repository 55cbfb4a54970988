"""Verification (paper eq. 21): per-point errors of cam2tool on an independent board pose.

e = (x_base − tcp) − (R·x_cam + T) for every verification touch seen at every verification
station: base-frame axes, mm. Pass when the largest |e| is within the tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import DegenerateDataError, InvalidInputError
from .solve import StationObservation, TouchObservation

#: the verification tolerance when none is set, mm: the one default (API, CLI, bundle, wizard)
DEFAULT_TOLERANCE_MM = 0.2
#: the verification stations a session normally captures (the wizard's names; V5, ... extra)
VERIFICATION_STATIONS: tuple[str, ...] = ("V1", "V2", "V3", "V4")
#: the largest tolerance accepted, mm: beyond it a verification checks nothing
MAX_TOLERANCE_MM = 100.0


def check_tolerance_mm(value) -> float:
    """The verification tolerance ``value`` (mm) as a float in (0, ``MAX_TOLERANCE_MM``].

    Raises
    ------
    InvalidInputError
        Not a number in that range (``err_tolerance_range``, field ``tolerance_mm``).
    """
    try:
        tol = float(value)
    except (TypeError, ValueError):
        tol = float("nan")
    if not (0 < tol <= MAX_TOLERANCE_MM):
        shown = str(tol) if tol == tol else repr(value)
        raise InvalidInputError(
            field="tolerance_mm", message_code="err_tolerance_range", params={"tol": shown},
            hint_code="hint_tolerance_range", hint_params={"max": f"{MAX_TOLERANCE_MM:g}"})
    return tol


@dataclass
class VerificationPoint:
    station: str
    label: str
    index: int
    error_mm: np.ndarray  # (3,) base axes

    @property
    def norm_mm(self) -> float:
        return float(np.linalg.norm(self.error_mm))

    def to_dict(self) -> dict[str, Any]:
        return {
            "station": self.station,
            "corner": self.label,
            "index": self.index,
            "error_mm": self.error_mm.tolist(),
            "norm_mm": self.norm_mm,
        }


@dataclass
class VerificationResult:
    points: list[VerificationPoint]
    tolerance_mm: float
    mean_mm: float = field(init=False)
    rms_mm: float = field(init=False)
    max_mm: float = field(init=False)

    def __post_init__(self) -> None:
        n = np.array([p.norm_mm for p in self.points])
        self.mean_mm = float(n.mean())
        self.rms_mm = float(np.sqrt(np.mean(n**2)))
        self.max_mm = float(n.max())

    @property
    def passed(self) -> bool:
        return self.max_mm <= self.tolerance_mm

    def worst(self, k: int = 3) -> list[VerificationPoint]:
        return sorted(self.points, key=lambda p: -p.norm_mm)[:k]

    def to_dict(self) -> dict[str, Any]:
        return {
            "mean_mm": self.mean_mm,
            "rms_mm": self.rms_mm,
            "max_mm": self.max_mm,
            "tolerance_mm": self.tolerance_mm,
            "passed": self.passed,
            "points": [p.to_dict() for p in self.points],
        }


def verify(
    cam2tool,
    touches: list[TouchObservation],
    stations: list[StationObservation],
    *,
    tolerance_mm: float = DEFAULT_TOLERANCE_MM,
) -> VerificationResult:
    """Eq. 21 for every (station, touch) pair where the touched circle is seen.

    Raises
    ------
    DegenerateDataError
        When no verification touch is seen at any verification station.
    """
    M = np.asarray(cam2tool, dtype=float)
    R, T = M[:3, :3], M[:3, 3]
    pts = []
    for s in stations:
        for t in touches:
            c = s.centres_cam[t.index]
            if not np.all(np.isfinite(c)):
                continue
            e = (t.base - s.tcp) - (R @ c + T)
            pts.append(VerificationPoint(s.name, t.label, t.index, e))
    if not pts:
        raise DegenerateDataError(message_code="err_no_verification_point",
                                  hint_code="hint_no_verification_point")
    return VerificationResult(pts, float(tolerance_mm))
