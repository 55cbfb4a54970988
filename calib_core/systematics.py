"""Systematic errors the paper cannot see: sensor scale, gantry squareness and axis scale.

- ``sensor_scale_ppm``: scale of the lifted centres against the printed board (similarity fit
  per station, all stations), independent of the robot. A print scale error looks the same.
- ``gantry_squareness_deg``: the angle between the camera-side displacements of the X and Y
  moves minus 90° (a rotation keeps angles, so R is not needed); X–Z and Y–Z with Z moves.
- ``axis_scale_ppm``: camera-side move length per commanded mm, with the sensor scale taken out.

The camera-side displacement per commanded move is the 3×k matrix ``G`` with
``d_s = G · (tcp_s − tcp_0)`` fitted over all stations (d_s the mean displacement of the circles
seen at both); ``G = −s·Rᵀ·A`` with s the sensor scale and A the gantry axis matrix.

Also the protocol checks that turn gross mistakes into clear errors (:func:`check_protocol`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .board import Board
from .errors import DegenerateDataError
from .messages import sentence
from .move_signs import displacement_fit_rms, reversed_fits, reversed_move
from .moves import moves_from_first
from .solve import StationObservation

AXES = "XYZ"
SCALE_WARN_PPM = 100.0
SQUARENESS_WARN_DEG = 0.01


@dataclass
class Systematics:
    """Estimates with 1σ; NaN where the session cannot tell (say so in ``sentences``)."""

    sensor_scale_ppm: float
    sensor_scale_ppm_sigma: float
    gantry_squareness_deg: dict[str, float]
    gantry_squareness_deg_sigma: dict[str, float]
    axis_scale_ppm: dict[str, float]
    axis_scale_ppm_sigma: dict[str, float]
    # (severity, sentence {code, params, message} of the catalog, code, raw numbers)
    sentences: list[tuple[str, dict, str, dict]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "sensor_scale_ppm": self.sensor_scale_ppm,
            "sensor_scale_ppm_sigma": self.sensor_scale_ppm_sigma,
            "gantry_squareness_deg": self.gantry_squareness_deg,
            "gantry_squareness_deg_sigma": self.gantry_squareness_deg_sigma,
            "axis_scale_ppm": self.axis_scale_ppm,
            "axis_scale_ppm_sigma": self.axis_scale_ppm_sigma,
            "sentences": [
                {"severity": s, "message": m["message"], "code": c, "params": p,
                 "message_code": m["code"], "message_params": m["params"]}
                for s, m, c, p in self.sentences
            ],
        }


def _mean_displacements(stations: list[StationObservation]):
    """(D, M): camera-side displacement and commanded move of each station from the first."""
    mv = moves_from_first(stations)
    return mv.seen_mm, mv.commanded_mm


def board_scales_ppm(stations: list[StationObservation], board: Board) -> np.ndarray:
    """Similarity scale (ppm) of the lifted board against the printed one, per station with
    ≥ 4 circles, in station order: ``board_rigidity(...)["scale_ppm"]`` of each, for all
    stations at once.

    The Umeyama scale of the best rotation R of the centred board points b onto the centred
    camera points p is ``Σ p·(R b) / Σ |b|²``; with ``H = Σ b pᵀ = U S Vᵀ`` the numerator is
    ``trace(R H) = S₁ + S₂ + det·S₃`` (det the sign that keeps R proper), so one batched SVD of
    3×3 matrices gives every station's scale (equal to the per-station fit to ~1e-9 ppm).
    """
    if not stations:
        return np.zeros(0)
    C = np.stack([s.centres_cam for s in stations])  # (n, N, 3)
    ok = np.all(np.isfinite(C), axis=2)
    keep = np.flatnonzero(ok.sum(axis=1) >= 4)
    if not len(keep):
        return np.zeros(0)
    w = ok[keep].astype(float)[..., None]  # (k, N, 1)
    n = w.sum(axis=1)  # (k, 1)
    B = board.points_mm()[None]  # (1, N, 3)
    P = np.where(w > 0, C[keep], 0.0)
    Bc = (B - (w * B).sum(axis=1, keepdims=True) / n[:, None]) * w
    Pc = (P - P.sum(axis=1, keepdims=True) / n[:, None]) * w
    H = np.einsum("kni,knj->kij", Bc, Pc)
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    scale = (S[:, 0] + S[:, 1] + d * S[:, 2]) / (Bc**2).sum(axis=(1, 2))
    return (scale - 1.0) * 1e6


def estimate_systematics(
    stations: list[StationObservation], board: Board, *, robot_sigma_mm: float = 0.01
) -> Systematics:
    """Estimate sensor scale, squareness and axis scales with honest 1σ (module docstring)."""
    scales = board_scales_ppm(stations, board)
    s_ppm = float(scales.mean()) if len(scales) else float("nan")
    s_sig = float(scales.std(ddof=1) / np.sqrt(len(scales))) if len(scales) > 1 else float("nan")

    D, M = _mean_displacements(stations)
    used = [a for a in range(3) if len(M) and np.abs(M[:, a]).max() >= 10.0]
    Mu = M[:, used] if used else np.zeros((len(M), 0))
    sq, sq_sig, ax, ax_sig = {}, {}, {}, {}
    if len(used) >= 2 and np.linalg.matrix_rank(Mu) == len(used):
        G, *_ = np.linalg.lstsq(Mu, D, rcond=None)  # (k, 3): row a = displacement per mm of a
        dof = len(M) - len(used)
        resid = D - Mu @ G
        # per-displacement noise: robot repeatability at both stations (camera noise averages out
        # over the circles); with spare stations the residuals tell it instead
        sigma_d = robot_sigma_mm * np.sqrt(2)
        if dof > 0:
            sigma_d = max(sigma_d, float(np.sqrt((resid**2).sum() / (3 * dof))))
        cov_rows = sigma_d**2 * np.linalg.inv(Mu.T @ Mu)  # same for each camera axis
        scale = 1.0 + (s_ppm if np.isfinite(s_ppm) else 0.0) * 1e-6
        for i, a in enumerate(used):
            g = G[i]
            length = float(np.linalg.norm(g))
            ax[AXES[a]] = (length / scale - 1.0) * 1e6
            ax_sig[AXES[a]] = float(np.sqrt(cov_rows[i, i]) / length * 1e6)
            if np.isfinite(s_sig):
                ax_sig[AXES[a]] = float(np.hypot(ax_sig[AXES[a]], s_sig))
        for i in range(len(used)):
            for j in range(i + 1, len(used)):
                gi, gj = G[i], G[j]
                cosang = gi @ gj / (np.linalg.norm(gi) * np.linalg.norm(gj))
                ang = np.degrees(np.arccos(np.clip(cosang, -1, 1))) - 90.0
                key = f"{AXES[used[i]]}{AXES[used[j]]}"
                # the angle moves by σ_d/|g·L| rad per row: combine both rows' σ
                si = np.sqrt(cov_rows[i, i]) / np.linalg.norm(gi)
                sj = np.sqrt(cov_rows[j, j]) / np.linalg.norm(gj)
                sq[key] = float(ang)
                sq_sig[key] = float(np.degrees(np.hypot(si, sj)))
    out = Systematics(s_ppm, s_sig, sq, sq_sig, ax, ax_sig)
    out.sentences = _sentences(out, len(stations))
    return out


def _signed(x: float, digits: int) -> str:
    return ("+" if x >= 0 else "-") + f"{abs(x):.{digits}f}"


def _sentences(s: Systematics, n_stations: int) -> list[tuple[str, dict, str, dict]]:
    """``(severity, sentence, code, raw numbers)`` per finding; the sentence's display params
    are rounded as its text shows them (calib_core/catalog/)."""
    out = []
    if np.isfinite(s.sensor_scale_ppm):
        sig = s.sensor_scale_ppm_sigma
        big = abs(s.sensor_scale_ppm) > max(SCALE_WARN_PPM, 3 * (sig if np.isfinite(sig) else 0))
        sp = {"ppm": s.sensor_scale_ppm, "sigma_ppm": sig}
        shown = {"ppm": f"{abs(s.sensor_scale_ppm):.0f}", "signed": _signed(s.sensor_scale_ppm, 0),
                 "pm": f" ± {sig:.0f}" if np.isfinite(sig) else ""}
        variant = (("sensor_scale_large" if s.sensor_scale_ppm > 0 else "sensor_scale_small")
                   if big else "sensor_scale_ok")
        out.append(("warning" if big else "info", sentence(variant, **shown), "sensor_scale", sp))
    for key, ang in s.gantry_squareness_deg.items():
        sig = s.gantry_squareness_deg_sigma[key]
        a, b = key
        qp = {"axes": key, "deg": ang, "sigma_deg": sig, "stations": n_stations}
        shown = {"a": a, "b": b, "deg": f"{abs(ang):.3f}", "signed": _signed(ang, 3),
                 "sigma": f"{sig:.3f}", "n": str(n_stations)}
        if sig > SQUARENESS_WARN_DEG:
            out.append(("info", sentence("gantry_squareness_unknown", **shown),
                        "gantry_squareness_unknown", qp))
        elif abs(ang) > max(SQUARENESS_WARN_DEG, 3 * sig):
            out.append(("warning", sentence("gantry_squareness_out", **shown),
                        "gantry_squareness", qp))
        else:
            out.append(("info", sentence("gantry_squareness_ok", **shown),
                        "gantry_squareness", qp))
    for axis, ppm in s.axis_scale_ppm.items():
        sig = s.axis_scale_ppm_sigma[axis]
        ap = {"axis": axis, "ppm": ppm, "sigma_ppm": sig}
        shown = {"axis": axis, "ppm": f"{abs(ppm):.0f}", "signed": _signed(ppm, 0),
                 "sigma": f"{sig:.0f}"}
        if abs(ppm) > max(SCALE_WARN_PPM, 3 * sig):
            out.append(("warning", sentence("axis_scale_farther" if ppm > 0
                                            else "axis_scale_shorter", **shown),
                        "axis_scale", ap))
        else:
            out.append(("info", sentence("axis_scale_ok", **shown), "axis_scale", ap))
    return out


#: check_protocol: the camera saw two moves this close in direction (deg) ...
SAME_WAY_CAMERA_DEG = 15.0
#: ... although the robot says they are at least this far apart (deg)
SAME_WAY_ROBOT_DEG = 45.0


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between the lines of two vectors, 0–90° (the sign of a move is not compared)."""
    return float(np.degrees(np.arccos(np.clip(abs(u @ v) / np.linalg.norm(u)
                                              / np.linalg.norm(v), -1, 1))))


def _line_cosines(V: np.ndarray) -> np.ndarray:
    """|cos| of the angle between the lines of every pair of rows of V (k, 3): (k, k)."""
    U = V / np.linalg.norm(V, axis=1)[:, None]
    return np.abs(U @ U.T)


def check_protocol(stations: list[StationObservation]) -> None:
    """Gross protocol mistakes as clear errors, before any solving.

    Each station's move from P0 is checked for its unit (seen / commanded length), then every
    pair of moves for "the camera saw them the same way although the robot says otherwise".
    The pairs are screened with one k×k product of unit vectors (microseconds at 200 stations,
    where a loop over the 20 000 pairs took 0.3 s); the few pairs near or past the thresholds
    are then decided one by one, in the order of the loop this replaces, with its arithmetic,
    so the same pair is named.

    Raises
    ------
    DegenerateDataError
        Clouds in the wrong unit (moves ~1000× off), two moves the camera saw in the same
        direction although the robot says otherwise (e.g. PY moved along X).
    """
    mv = moves_from_first(stations)
    seen = np.linalg.norm(mv.seen_mm, axis=1)
    commanded = np.linalg.norm(mv.commanded_mm, axis=1)
    ratios = seen / np.maximum(commanded, 1e-12)
    bad = np.flatnonzero((ratios < 0.05) | (ratios > 20))
    if len(bad):  # the first station in order, as the station-by-station check named it
        k = bad[0]
        name, ratio = stations[mv.index[k]].name, float(ratios[k])
        raise DegenerateDataError(
            message_code="err_units_move_ratio_" + ("metres" if ratio < 0.05 else "mm"),
            params={"station": name, "seen": f"{seen[k]:.4g}",
                    "mm": f"{commanded[k]:.1f}", "ratio": f"{ratio:.4g}"},
            hint_code="hint_units_session_json",
            station=name,
            ratio=ratio,
        )
    if len(mv.index) < 2:
        return
    names = [stations[i].name for i in mv.index]
    D, M = mv.seen_mm, mv.commanded_mm
    # screen with a margin of 1e-9 in cos (≈ 1e-7° here) for the rounding of the product;
    # NaN (a zero vector) screens out, as it failed both comparisons in the loop
    margin = 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):
        near = ((_line_cosines(D) > np.cos(np.radians(SAME_WAY_CAMERA_DEG)) - margin)
                & (_line_cosines(M) < np.cos(np.radians(SAME_WAY_ROBOT_DEG)) + margin))
    for i, j in np.argwhere(np.triu(near, 1)):  # row-major: the loop's order of pairs
        cam, rob = _angle_deg(D[i], D[j]), _angle_deg(M[i], M[j])
        if cam < SAME_WAY_CAMERA_DEG and rob > SAME_WAY_ROBOT_DEG:
            raise DegenerateDataError(
                message_code="err_moves_same_way",
                params={"a": names[i], "b": names[j], "deg": f"{rob:.0f}"},
                hint_code="hint_moves_recapture", hint_params={"station": names[j]},
                stations=[names[i], names[j]],
            )


def check_move_signs(stations: list[StationObservation]) -> None:
    """A move recorded with the wrong sign: flipping it makes the displacements fit far better.

    The fit with each station's move reversed comes in closed form for all stations at once
    (:func:`calib_core.move_signs.reversed_fits`, linear in stations); the stations a decision
    hangs on (within the closed form's bounds of the best one, or whose reversed fit may be
    one-directional) are refit exactly, in station order, so the same station is named with
    the same factor as by one refit per station.

    Raises
    ------
    DegenerateDataError
        Naming the station whose recorded TCP move looks sign-flipped.
    """
    base = displacement_fit_rms(stations)
    if base < 0.5:  # mm: a sign error of a ≥ 10 mm move leaves residuals of several mm
        return
    fits = reversed_fits(stations)
    exact = set(np.flatnonzero(fits.maybe_one_direction).tolist())
    lo, hi = fits.lo_mm[1:], fits.hi_mm[1:]
    unknown = ~(np.isfinite(lo) & np.isfinite(hi))
    exact |= set((np.flatnonzero(unknown) + 1).tolist())
    if np.any(lo[~unknown] < 0.1 * base):  # a station could be named: refit the contenders
        best_hi = float(hi[~unknown].min())
        exact |= set((np.flatnonzero(~unknown & (lo <= best_hi)) + 1).tolist())
    best, best_name = base, None
    for i in sorted(exact):
        r = displacement_fit_rms(reversed_move(stations, i))
        if r < best:
            best, best_name = r, stations[i].name
    if best_name is not None and best < 0.1 * base:
        raise DegenerateDataError(
            message_code="err_move_sign_recorded",
            params={"station": best_name, "factor": f"{base / best:.0f}"},
            hint_code="hint_move_sign_recorded", hint_params={"station": best_name},
            station=best_name,
        )


@dataclass
class Corrections:
    """Corrections applied before solving (both default off; shown in the result).

    ``sensor_scale``: camera-frame centres are divided by it (1 + ppm·1e-6).
    ``axis_matrix``: (3, 3) commanded → Cartesian base, applied to TCPs and touched coordinates
    (``x_cartesian = A · x_commanded``); columns = the actual move per commanded mm along X, Y, Z,
    x along the actual X axis, the actual Y axis in the xy plane (upper triangular).
    When the axis matrix is applied, cam2tool is expressed in that Cartesian frame: at run time a
    camera point maps to commanded coordinates as ``A⁻¹·(R·c + T) + tcp``.
    """

    sensor_scale: float = 1.0
    axis_matrix: np.ndarray = field(default_factory=lambda: np.eye(3))
    applied: list[str] = field(default_factory=list)  # axis components that were significant

    @property
    def active(self) -> bool:
        return self.sensor_scale != 1.0 or not np.array_equal(self.axis_matrix, np.eye(3))

    def stations(self, stations: list[StationObservation]) -> list[StationObservation]:
        A = self.axis_matrix
        return [
            StationObservation(s.name, A @ s.tcp, s.centres_cam / self.sensor_scale)
            for s in stations
        ]

    def touches(self, touches):
        from .solve import TouchObservation

        return [TouchObservation(t.index, self.axis_matrix @ t.base, t.label) for t in touches]

    def to_dict(self) -> dict[str, Any]:
        return {
            "sensor_scale_ppm": (self.sensor_scale - 1.0) * 1e6,
            "axis_matrix": self.axis_matrix.tolist(),
            "axis_components_applied": self.applied,
        }


def estimate_axis_matrix(
    stations: list[StationObservation], sensor_scale: float = 1.0, *, include_z: bool = False
):
    """Gantry axis matrix A (3, 3) from the camera-side displacements (module docstring).

    Only the XY block (X and Y scale, XY squareness) unless ``include_z``: the Z column
    multiplies the ~500 mm camera-to-board lever arm in T, and short Z moves determine it too
    poorly to apply (measured: benchmarks/systematics.py).

    The camera sees a commanded move m as d = −s·Rᵀ·A·m. Fitting G (d per commanded mm, one
    column per moved axis) and taking the QR decomposition of −G/s = Rᵀ·A_used gives A's
    upper-triangular block (positive diagonal) without knowing R. Axes without moves keep I.

    Raises
    ------
    DegenerateDataError
        Without moves of at least 10 mm along both X and Y.
    """
    D, M = _mean_displacements(stations)
    used = [a for a in range(3) if len(M) and np.abs(M[:, a]).max() >= 10.0]
    if not include_z:
        used = [a for a in used if a < 2]
    if used[:2] != [0, 1] or np.linalg.matrix_rank(M[:, used]) < len(used):
        raise DegenerateDataError(message_code="err_axis_matrix_needs_xy",
                                  hint_code="hint_axis_matrix_needs_xy")
    # fit on all moved axes (a Z component must not leak into X/Y), keep the used block
    moved = [a for a in range(3) if np.abs(M[:, a]).max() >= 10.0]
    G_all, *_ = np.linalg.lstsq(M[:, moved], D, rcond=None)
    G = G_all[[moved.index(a) for a in used]]  # (k, 3)
    Q, U = np.linalg.qr(-G.T / sensor_scale)  # (3, k), (k, k)
    signs = np.sign(np.diag(U))
    U = U * signs[:, None]
    A = np.eye(3)
    A[: len(used), : len(used)] = U
    return A


def significant_axis_matrix(s: Systematics, *, k_sigma: float = 2.0):
    """Axis matrix (3, 3) from the XY estimates that are significant (|value| > k·σ, k = 2).

    Applying an estimate that is no larger than its noise only adds that noise (measured: the
    full estimate raises the test-point error 1.7× on a square gantry), so each of X scale,
    Y scale and XY squareness enters only when the session resolves it.
    Returns (A, applied) with ``applied`` naming the components used.
    """
    def pick(value, sigma):
        ok = np.isfinite(value) and np.isfinite(sigma) and abs(value) > k_sigma * sigma
        return (float(value) if ok else 0.0), ok

    sx, use_sx = pick(s.axis_scale_ppm.get("X", np.nan), s.axis_scale_ppm_sigma.get("X", np.nan))
    sy, use_sy = pick(s.axis_scale_ppm.get("Y", np.nan), s.axis_scale_ppm_sigma.get("Y", np.nan))
    sq, use_sq = pick(s.gantry_squareness_deg.get("XY", np.nan),
                      s.gantry_squareness_deg_sigma.get("XY", np.nan))
    A = np.eye(3)
    A[0, 0] = 1.0 + sx * 1e-6
    # squareness = angle(X, Y) − 90°: the Y axis is turned by −squareness toward +X
    d = np.radians(-sq)
    A[:2, 1] = (1.0 + sy * 1e-6) * np.array([np.sin(d), np.cos(d)])
    applied = [n for n, u in (("X scale", use_sx), ("Y scale", use_sy), ("XY squareness", use_sq))
               if u]
    return A, applied
