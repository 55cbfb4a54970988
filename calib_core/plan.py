"""Station plans: where to put the gantry for the calibration captures (base frame, mm).

- ``paper``: P0, P0 + step·X, P0 + step·Y (the paper's §4.1 protocol, step 40 mm).
- ``recommended``: a 3×3 grid of stations in the XY plane around P0 at ±step (opposite
  directions and diagonals), plus a second level one step farther from the board (+Z) with five
  stations (centre and the four diagonals) — 14 stations. The step is the longest move that
  keeps the whole board in view, computed from the first capture (:func:`max_step_mm`); farther
  from the board the view is wider, so the upper level keeps the board in view too.
  Why: in the paper's protocol the four touches carry more rotation information than the two
  40 mm moves, so a few extra stations barely help; the rotation information of the moves grows
  with the spread of the stations, in XY and in Z (measured: benchmarks/accuracy.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from .errors import DegenerateDataError

DEFAULT_STEP_MM = 40.0
#: the paper's three calibration stations: P0, then moved along base X (PX) and Y (PY)
PAPER_STATIONS: tuple[str, ...] = ("P0", "PX", "PY")

#: the station plans a session walks, the default first (API, wizard, PLC planner)
PlanKind = Literal["recommended", "paper"]
PLANS: tuple[str, ...] = get_args(PlanKind)


@dataclass
class StationPlan:
    """Named commanded TCPs (base frame, mm), the first is P0."""

    kind: str
    names: list[str]
    tcps: list[np.ndarray]
    step_mm: float

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "step_mm": self.step_mm,
            "stations": [
                {"name": n, "tcp": t.tolist()} for n, t in zip(self.names, self.tcps, strict=True)
            ],
        }


def paper_plan(p0_tcp, *, step_mm: float | None = None) -> StationPlan:
    s = float(step_mm or DEFAULT_STEP_MM)
    p0 = np.asarray(p0_tcp, dtype=float)
    return StationPlan(
        "paper", list(PAPER_STATIONS), [p0, p0 + [s, 0, 0], p0 + [0, s, 0]], s
    )


def recommended_plan(
    p0_tcp, *, step_mm: float | None = None, z_step_mm: float | None = None
) -> StationPlan:
    """3×3 XY grid at ±step around P0 (P0, PX, PY first), plus centre and diagonals at +Z."""
    s = float(step_mm or DEFAULT_STEP_MM)
    z = float(z_step_mm if z_step_mm is not None else s)
    p0 = np.asarray(p0_tcp, dtype=float)
    grid = [
        ("P0", 0, 0), ("PX", 1, 0), ("PY", 0, 1), ("PXn", -1, 0), ("PYn", 0, -1),
        ("PXY", 1, 1), ("PXnY", -1, 1), ("PXYn", 1, -1), ("PXnYn", -1, -1),
    ]
    upper = [("PZ", 0, 0), ("PZXY", 1, 1), ("PZXnY", -1, 1), ("PZXYn", 1, -1), ("PZXnYn", -1, -1)]
    names = [g[0] for g in grid] + [g[0] for g in upper]
    tcps = [p0 + [i * s, j * s, 0.0] for _, i, j in grid] + [
        p0 + [i * s, j * s, z] for _, i, j in upper
    ]
    return StationPlan("recommended", names, tcps, s)


def max_step_mm(
    centres_px, centres_cam, image_size: tuple[int, int], *, diameter_mm: float,
    safety: float = 0.9, margin_px: float = 8.0,
) -> float:
    """Longest move (mm, any direction in the board plane) that keeps the board in view.

    From the first capture: the smallest distance from the detected centres' bounding box to the
    image border (less one circle radius and ``margin_px``), times the board's mm per pixel
    measured from the lifted centres. Any direction is safe because each image component of a
    move is no longer than the move itself.

    Parameters
    ----------
    centres_px : (N, 2) detected centres [u, v] px
    centres_cam : (N, 3) lifted centres, camera mm (NaN allowed)
    image_size : (W, H) px
    """
    px = np.asarray(centres_px, dtype=float)
    cam = np.asarray(centres_cam, dtype=float)
    ok = np.all(np.isfinite(cam), axis=1) & np.all(np.isfinite(px), axis=1)
    if ok.sum() < 3:
        raise DegenerateDataError(message_code="err_plan_few_centres")
    i, j = np.triu_indices(int(ok.sum()), 1)
    d_px = np.linalg.norm(px[ok][i] - px[ok][j], axis=1)
    d_mm = np.linalg.norm(cam[ok][i] - cam[ok][j], axis=1)
    mm_per_px = float(np.sum(d_mm) / np.sum(d_px))
    radius_px = 0.5 * diameter_mm / mm_per_px
    W, H = image_size
    lo, hi = px[ok].min(axis=0), px[ok].max(axis=0)
    room = min(lo[0], W - 1 - hi[0], lo[1], H - 1 - hi[1]) - radius_px - margin_px
    return max(0.0, float(room * mm_per_px * safety))


#: verification stations around the centred TCP, as fractions of the plan step (x, y) and mm (z):
#: spread in XY, and one 60 mm farther from the board (a scale error is invisible at the
#: calibration distance, backend/workflow.py)
VERIFICATION_OFFSETS = ((-0.5, -0.3, 0.0), (0.5, -0.3, 0.0), (0.4, 0.3, 0.0), (-0.2, 0.2, 60.0))


def verification_plan(
    p0_tcp, touches_base, verification_touches_base, *, step_mm: float | None = None
) -> StationPlan:
    """Verification stations V1–V4 after the board was moved (base frame, mm).

    The centroid of the touched corners is one fixed point of the board: moving the gantry by
    the centroid's displacement puts that point where P0's camera saw it (the gantry only
    translates), whatever the board's new rotation. The four stations spread around that TCP.

    Parameters
    ----------
    p0_tcp : (3,) P0's TCP, base mm
    touches_base, verification_touches_base : (K, 3) the same K ≥ 1 corners touched before and
        after the board moved, in the same order, base mm
    step_mm : the calibration plan's step (default 40)

    Raises
    ------
    DegenerateDataError
        if the two sets of touches do not pair up.
    """
    before = np.asarray(touches_base, dtype=float).reshape(-1, 3)
    after = np.asarray(verification_touches_base, dtype=float).reshape(-1, 3)
    if len(before) == 0 or before.shape != after.shape:
        raise DegenerateDataError(
            message_code="err_plan_verification_corners",
            params={"before": str(len(before)), "after": str(len(after))},
            hint_code="hint_plan_verification_corners")
    s = float(step_mm or DEFAULT_STEP_MM)
    centred = np.asarray(p0_tcp, dtype=float) + after.mean(axis=0) - before.mean(axis=0)
    names = [f"V{i + 1}" for i in range(len(VERIFICATION_OFFSETS))]
    tcps = [centred + [fx * s, fy * s, z] for fx, fy, z in VERIFICATION_OFFSETS]
    return StationPlan("verification", names, tcps, s)
