"""The displacement fit with one station's move reversed, for every station at once.

The move-sign check (:func:`calib_core.systematics.check_move_signs`) asks, per station i,
how well the camera-side displacements fit the robot moves when i's move from P0 is reversed
(``t_i → 2·t_0 − t_i``). Refitting the rotation per station is quadratic in stations; this
module gets every station's fit from one pass, in closed form.

The fit (:func:`calib_core.solve.procrustes_rotation`) centres each circle k over the stations
that see it: camera ``a_sk = c_sk − c̄_k`` (mm, camera frame), robot ``e_sk = t_s − t̄_k`` (mm,
base). Its residual sum of squares at the best proper rotation is

    RSS = Σ|a|² + Σ|e|² − 2·(σ₁ + σ₂ + det·σ₃),   σ the singular values of M = −Σ e aᵀ.

Reversing station i's move adds ``δ_i = 2·(t_0 − t_i)`` to its TCP. Per circle k it sees, t̄_k
moves by δ_i/n_k; since Σ_s a_sk = 0 the cross term changes by a rank one, and the robot
scatter by the variance update of one sample:

    M_i   = M − δ_i·α_iᵀ,                       α_i = Σ_k a_ik
    Σ|e|² → Σ|e|² + 2·δ_i·ε_i + |δ_i|²·q_i,      ε_i = Σ_k e_ik,  q_i = Σ_k (1 − 1/n_k)

(sums over the circles i sees), so one batched SVD of 3×3 matrices gives every RSS_i.

The closed form subtracts sums of squares of the moves, so its last digits are not the refit's:
it comes with bounds (``lo_mm`` ≤ the refit's rms ≤ ``hi_mm``, a margin of 1e-8 of the sums,
about 10⁶ times the rounding) and flags the stations whose reversed fit may be one-directional
(where the refit raises), so a caller can refit exactly the few stations a decision hangs on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .solve import StationObservation, _displacement_residuals, procrustes_rotation

#: relative margin on the closed form's sums (rounding is ~1e-15 of them)
REL_MARGIN = 1e-8
#: procrustes_rotation refuses a fit with σ₂ below this fraction of σ₁ (one direction)
ONE_DIRECTION = 1e-9


def displacement_fit_rms(stations: list[StationObservation]) -> float:
    """Rms (mm) of ``|R·(c_sk − c̄_k) + (t_s − t̄_k)|`` over the seen circles at the Procrustes R.

    Raises
    ------
    DegenerateDataError
        As :func:`calib_core.solve.procrustes_rotation` (moves along one direction only).
    """
    C = np.array([s.centres_cam for s in stations])
    vis = np.all(np.isfinite(C), axis=2)
    tcps = np.array([s.tcp for s in stations])
    R = procrustes_rotation(stations)
    r = _displacement_residuals(C, tcps, R, vis)
    return float(np.sqrt(np.mean(r[vis] ** 2)))


def reversed_move(stations: list[StationObservation], i: int) -> list[StationObservation]:
    """The stations with station i's move from station 0 reversed (``t_i → 2·t_0 − t_i``)."""
    out = list(stations)
    s = stations[i]
    out[i] = StationObservation(s.name, 2 * stations[0].tcp - s.tcp, s.centres_cam)
    return out


@dataclass
class ReversedFits:
    """Per station (index as ``stations``; station 0 is never reversed: NaN, False).

    ``rms_mm``: closed-form rms of the fit with that station's move reversed;
    ``lo_mm``/``hi_mm``: bounds of what :func:`displacement_fit_rms` of
    :func:`reversed_move` gives (NaN where the closed form is not finite);
    ``maybe_one_direction``: that refit may raise (flag it and refit exactly).
    """

    rms_mm: np.ndarray
    lo_mm: np.ndarray
    hi_mm: np.ndarray
    maybe_one_direction: np.ndarray


def reversed_fits(stations: list[StationObservation]) -> ReversedFits:
    """Every station's fit with its move reversed, in one pass (module docstring)."""
    C = np.array([s.centres_cam for s in stations])  # (S, N, 3), NaN = not seen
    tcps = np.array([s.tcp for s in stations])  # (S, 3)
    vis = np.all(np.isfinite(C), axis=2)
    W = vis.astype(float)
    n_k = W.sum(axis=0)  # (N,)
    n_safe = np.maximum(n_k, 1.0)
    Cz = np.where(vis[..., None], C, 0.0)
    cbar = Cz.sum(axis=0) / n_safe[:, None]
    tbar = (W.T @ tcps) / n_safe[:, None]
    a = (Cz - cbar) * W[..., None]  # (S, N, 3), 0 where not seen
    e = (tcps[:, None, :] - tbar) * W[..., None]
    A2, B2 = float((a**2).sum()), float((e**2).sum())
    M = -np.einsum("ski,skj->ij", e, a)  # Σ b aᵀ with b = −e, as procrustes_rotation
    n_vis = float(W.sum())

    delta = 2.0 * (tcps[0] - tcps)  # (S, 3)
    alpha = a.sum(axis=1)
    e_sum = e.sum(axis=1)
    q = W @ (1.0 - 1.0 / n_safe)
    B2_i = B2 + 2.0 * np.einsum("si,si->s", delta, e_sum) + (delta**2).sum(axis=1) * q
    M_i = M[None] - delta[:, :, None] * alpha[:, None, :]  # (S, 3, 3)
    with np.errstate(invalid="ignore", over="ignore"):
        finite = np.isfinite(M_i).all(axis=(1, 2)) & np.isfinite(B2_i)
        U, sv, Vt = np.linalg.svd(np.where(finite[:, None, None], M_i, 0.0))
        det = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
        trace = sv[:, 0] + sv[:, 1] + det * sv[:, 2]
        rss = A2 + B2_i - 2.0 * trace

        # margins: the sums the closed form cancels, and what the coordinates' size costs
        dn, an, en = (np.linalg.norm(v, axis=1) for v in (delta, alpha, e_sum))
        c_max = float(np.abs(Cz).max()) if Cz.size else 0.0
        t_max = float(np.abs(tcps).max()) if tcps.size else 0.0
        coord = 1e-12 * n_vis * (c_max + t_max) ** 2
        err_M = (REL_MARGIN * (np.sqrt(A2 * np.maximum(B2_i, 0.0)) + np.linalg.norm(M)
                               + dn * an) + coord)
        err_rss = (REL_MARGIN * (A2 + B2 + 2 * dn * en + dn**2 * q + 2 * dn * an)
                   + 4 * np.sqrt(3) * err_M + coord)
        n_div = max(n_vis, 1.0)
        rms = np.sqrt(np.maximum(rss, 0.0) / n_div)
        lo = np.sqrt(np.maximum(rss - err_rss, 0.0) / n_div)
        hi = np.sqrt(np.maximum(rss + err_rss, 0.0) / n_div)
        clear = sv[:, 1] - err_M >= ONE_DIRECTION * np.maximum(sv[:, 0] + err_M, 1e-300)
    for v in (rms, lo, hi):
        v[~finite] = np.nan
    maybe = ~(finite & clear)
    rms[0] = lo[0] = hi[0] = np.nan
    maybe[0] = False
    return ReversedFits(rms, lo, hi, maybe)
