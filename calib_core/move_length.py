"""Camera-seen against commanded move length, with its 1σ from the session's noise.

For each move from the first station (:func:`calib_core.moves.moves_from_first`) the ratio
``r_i = |d_i| / |m_i|`` (camera mm over commanded base mm); the figure is ``mean(r) − 1`` in ppm.
It mixes the sensor's scale and the gantry's axis scales (calib_core.systematics separates them).

Its 1σ comes from the noise the solver estimated (1σ per axis, mm), not from the truth: each
station's position error is ``e_s`` with variance ``σ_robot² + σ_camera²/n_i`` per axis (robot
repeatability, plus camera noise averaged over the ``n_i`` circles the move uses), so
``r_i − E r_i ≈ u_i·(e_i − e_0)/L_i`` (``u_i``, ``L_i``: commanded direction and length). The
moves share the first station: ``cov(r_i, r_j) = (u_i·u_j)(σ_robot² + σ_camera²/max(n_i, n_j))
/(L_i L_j)`` for i ≠ j, ``2(σ_robot² + σ_camera²/n_i)/L_i²`` for i = j, and the mean's variance
is the sum of that matrix over k².

A deviation is stated as a finding only when it is significant (``|ppm| > SIGNIFICANT_SIGMA·σ``);
otherwise it is said to be consistent with noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .moves import moves_from_first
from .solve import StationObservation

#: a deviation larger than this many σ is a finding
SIGNIFICANT_SIGMA = 3.0


@dataclass(frozen=True)
class MoveLengthRatio:
    """``ppm``: (mean camera/commanded length ratio − 1)·1e6; ``sigma_ppm``: its 1σ (NaN when
    the noise is unknown); ``moves``: how many moves; ``length_mm``: their mean commanded
    length."""

    ppm: float
    sigma_ppm: float
    moves: int
    length_mm: float

    @property
    def significant(self) -> bool:
        """True when the deviation exceeds SIGNIFICANT_SIGMA·σ (False when σ is unknown)."""
        return bool(np.isfinite(self.sigma_ppm)
                    and abs(self.ppm) > SIGNIFICANT_SIGMA * self.sigma_ppm)


def move_length_ratio(
    stations: list[StationObservation], *, robot_mm: float | None, camera_mm: float | None,
) -> MoveLengthRatio | None:
    """The move-length ratio of ``stations`` (module docstring); None without a usable move.

    ``robot_mm``, ``camera_mm``: 1σ per axis (mm) the solve estimated or assumed; None (or
    not finite) for robot makes σ unknown (NaN), None for camera counts as 0.
    """
    mv = moves_from_first(stations)
    length = np.linalg.norm(mv.commanded_mm, axis=1)
    keep = length > 0
    if not keep.any():
        return None
    seen = np.linalg.norm(mv.seen_mm[keep], axis=1)
    L = length[keep]
    n = mv.common[keep].astype(float)
    ratios = seen / L
    ppm = (float(np.mean(ratios)) - 1.0) * 1e6
    k = len(L)
    sigma_ppm = float("nan")
    if robot_mm is not None and np.isfinite(robot_mm):
        cam2 = float(camera_mm) ** 2 if camera_mm is not None and np.isfinite(camera_mm) else 0.0
        u = mv.commanded_mm[keep] / L[:, None]
        shared = robot_mm**2 + cam2 / np.maximum(n[:, None], n[None, :])
        cov = (u @ u.T) * shared / np.outer(L, L)
        np.fill_diagonal(cov, 2 * (robot_mm**2 + cam2 / n) / L**2)
        sigma_ppm = float(np.sqrt(max(cov.sum(), 0.0)) / k * 1e6)
    return MoveLengthRatio(ppm, sigma_ppm, k, float(L.mean()))
