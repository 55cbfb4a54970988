"""What the solve's 1σ means for a point the camera sees: the expected error at a distance.

A camera point ``p`` (camera frame, mm) maps to ``X_tool = R·p + T``. Small errors ``δθ`` of the
rotation (about tool x, y, z, rad) and ``δT`` (mm) move it by ``δθ × (R·p) + δT``. With the
solve's independent 1σ per component (``rotation_sigma_deg``, ``translation_sigma_mm``; their
correlations are not reported, so they are left out) the RMS length of that error is

    e(p) = sqrt( Σ_i σθ_i² · |e_i × R·p|²  +  Σ_i σT_i² )

For the operator it is evaluated on the optical axis at the working distance (the mean depth of
the board centres the camera measured): the typical error a point picked there will carry.
"""

from __future__ import annotations

import numpy as np


def expected_error_mm(cam2tool, rotation_sigma_deg, translation_sigma_mm,
                      distance_mm: float) -> float:
    """1σ RMS 3D error (mm) of a camera point on the optical axis at ``distance_mm``.

    Parameters
    ----------
    cam2tool : (4, 4) camera → tool, mm
    rotation_sigma_deg : (3,) 1σ of the small rotation about tool x, y, z, degrees
    translation_sigma_mm : (3,) 1σ of T, mm
    distance_mm : depth along the camera's optical axis (+z), mm
    """
    M = np.asarray(cam2tool, dtype=float)
    q = M[:3, :3] @ np.array([0.0, 0.0, float(distance_mm)])  # the point, tool axes (no T)
    s_rot = np.radians(np.asarray(rotation_sigma_deg, dtype=float))
    s_t = np.asarray(translation_sigma_mm, dtype=float)
    lever = np.linalg.norm(np.cross(np.eye(3), q), axis=1)  # |e_i × q|
    return float(np.sqrt(np.sum((s_rot * lever) ** 2) + np.sum(s_t**2)))


def working_distance_mm(centres_cam_per_station) -> float | None:
    """Mean depth (camera z, mm) of the lifted board centres over stations; None if none."""
    zs = [np.asarray(c, dtype=float)[:, 2] for c in centres_cam_per_station if c is not None
          and len(c)]
    z = np.concatenate(zs) if zs else np.array([])
    z = z[np.isfinite(z)]
    return float(z.mean()) if z.size else None
