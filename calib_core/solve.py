"""Gantry hand-eye solvers: camera → tool from pure translations plus touched circle centres.

Model (mm): a circle k fixed in the base frame at ``b_k`` is seen from station s (TCP ``t_s``,
base frame) at ``c_sk`` in the camera frame, with

    b_k = R · c_sk + T + t_s          (paper eq. 2–3 with ^B_T H = [I, t_s])

so a robot move Δt is seen by the camera as Δc = −Rᵀ·Δt: the board is fixed, so the camera sees it
move opposite to the robot. ``cam2tool = [R, T; 0, 1]`` (the paper's ^T_C H).

Methods (same result type):

- ``paper``: faithful reproduction of the paper. R = M_A·M_B⁻¹ (eq. 9–11) from two moves; the
  camera-side move T_B of each move is the Danish weighted mean (eq. 20) of the per-circle
  displacements (eq. 15, sign flipped to be the camera's motion); T is the Danish weighted mean
  over the touched circles of x_tool − R·x_cam at P0 (eq. 12–13). R is *not* orthogonalized.
- ``lsq`` (default): R by orthogonal Procrustes over all circle displacements of all stations
  (det = +1); T by robust IRLS over every touched circle seen at every station; then a joint
  weighted least-squares refinement of R, T, the true TCPs and every circle's base position,
  weighting robot, touch and camera noise (variable projection: for a fixed R the problem is
  linear; it is solved by eliminating the TCPs, calib_core/joint.py, so the cost grows
  linearly with the stations). 1σ uncertainties come from its covariance.

Noise model (lsq). Robot repeatability and touch accuracy are settings (:class:`NoiseModel`,
session meta ``robot_repeatability_mm`` / ``touch_sigma_mm``), used as *priors*: the camera,
robot and touch variances are re-estimated from the residuals (Förstner's variance-component
estimation, σ²_g = Σ w·v² / r_g with r_g the group's redundancy from the hat matrix), iterated
with the robust weights. A group whose redundancy stays below ``MIN_REDUNDANCY`` (e.g. a single
touch) keeps its prior. The result's ``noise`` says which; a setting more than 2× off the
estimate is a warning. The covariance is widened by r/(r − 2) per estimated group (Student-t),
so the 1σ of a 3-station session stays honest though its σ's come from few residuals.

Refusal. Robust weights never leave an axis with fewer than two touches. A result whose 1σ
exceeds 1 mm or 1° or whose |T| exceeds 2 m is not returned: :class:`UncertainSolutionError`
names the likeliest reason (e.g. mirrored corner names).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .errors import DegenerateDataError, InvalidInputError
from .joint import GROUPS, JointProblem
from .messages import english
from .robust import MAD_TO_SIGMA, danish_mean, danish_weights, huber_weights
from .transforms import (
    euler_from_rotation,
    nearest_rotation,
    quat_from_rotation,
    skew,
    transform_from,
)

Method = Literal["lsq", "paper"]  # the default first (calib_core.options.METHODS)
MIN_MOVE_MM = 10.0
MIN_MOVE_ANGLE_DEG = 20.0
DEFAULT_ROBOT_MM = 0.01  # 1σ per axis: a good gantry's repeatability
DEFAULT_TOUCH_MM = 0.02  # 1σ per axis: a careful contact touch with a pointed tool
#: least redundancy (≈ degrees of freedom) of a group for its σ to be estimated, not the prior
MIN_REDUNDANCY = {"camera": 10.0, "robot": 2.0, "touch": 2.0}
# 1 µm: below any gantry, touch or structured-light camera. Smaller σ only ill-condition the
# joint normal equations (weights 1/σ²): with exact centres the camera σ sat at 0.1 µm and the
# Gauss–Newton rotation steps lost their accuracy (benchmark oracle: z rotation 2.3× its own
# 1σ, worse than the paper's two moves; at 1 µm it matches its 1σ).
SIGMA_FLOOR_MM = 1e-3
NOISE_MISMATCH = 2.0  # a finding when estimate and setting differ by more than this factor
MAX_REWEIGHT = 12
SIGMA_RTOL = 0.02  # variance components settled: changes below 2 % of σ (no effect on R, T)
MAX_SIGMA_MM = 1.0  # refuse a translation 1σ above this
MAX_SIGMA_DEG = 1.0  # or a rotation 1σ above this
MAX_TRANSLATION_MM = 2000.0  # or |T| above this


class UncertainSolutionError(DegenerateDataError):
    """The solve ran but the data do not determine its answer (σ or |T| out of bounds).

    Fields: ``what`` (translation, rotation, translation_length, not_finite), ``value``,
    ``limit``, and ``reason`` (a sentence: the likeliest cause).
    """

    code = "uncertain_solution"

    def __init__(self, *, what: str, value: float, limit: float,
                 reason: dict[str, Any], unit: str = "") -> None:
        super().__init__(
            message_code=f"err_uncertain_{what}",
            params={"value": _big(value), "limit": f"{limit:g}", "unit": unit},
            hint_code=reason["code"], hint_params=reason["params"],
            what=what, value=value, limit=limit, reason=reason)


@dataclass
class StationObservation:
    """Circle centres seen at one station: ``centres_cam`` (N, 3) camera mm, NaN rows = missing."""

    name: str
    tcp: np.ndarray
    centres_cam: np.ndarray

    def __post_init__(self) -> None:
        self.tcp = np.asarray(self.tcp, dtype=float).reshape(3)
        self.centres_cam = np.asarray(self.centres_cam, dtype=float)
        if self.centres_cam.ndim != 2 or self.centres_cam.shape[1] != 3:
            raise InvalidInputError(
                message_code="err_station_centres_shape",
                params={"station": self.name, "shape": str(self.centres_cam.shape)},
                station=self.name,
            )
        if not np.all(np.isfinite(self.tcp)):
            raise InvalidInputError(message_code="err_station_tcp_not_finite",
                                    params={"station": self.name}, station=self.name)

    @property
    def visible(self) -> np.ndarray:
        return np.all(np.isfinite(self.centres_cam), axis=1)


@dataclass
class TouchObservation:
    """A touched circle: board point ``index``, ``base`` (3,) mm, ``label`` ("A" or "(r, c)")."""

    index: int
    base: np.ndarray
    label: str

    def __post_init__(self) -> None:
        self.base = np.asarray(self.base, dtype=float).reshape(3)


@dataclass
class NoiseModel:
    """Prior 1σ per axis, mm: robot repeatability, contact touch, camera centre (None = none).

    With ``estimate`` (default) ``solve_lsq`` replaces each by its variance-component estimate
    where the data have the redundancy (see :mod:`calib_core.joint`); ``estimate=False`` uses
    them as given (the camera σ is then still taken from the residuals when ``camera_mm`` is
    None).
    """

    robot_mm: float = DEFAULT_ROBOT_MM
    touch_mm: float = DEFAULT_TOUCH_MM
    camera_mm: float | None = None
    estimate: bool = True


@dataclass
class Diagnostic:
    """One finding, with a plain sentence for the operator: ``extra["message_code"]`` (default
    ``code``) + ``extra["params"]`` name it in the catalog, which renders ``message``."""

    code: str
    severity: Literal["info", "warning", "error"]
    message: str
    value: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if "params" in self.extra:
            self.message = english(self.extra.get("message_code") or self.code,
                                   self.extra["params"], self.message)

    def to_dict(self) -> dict[str, Any]:
        return {
            "code": self.code,
            "severity": self.severity,
            "message": self.message,
            "value": self.value,
            **self.extra,
        }


@dataclass
class TouchResidual:
    """Touch minus the solver's estimate of that circle's base position (mm, base axes)."""

    label: str
    index: int
    residual_mm: np.ndarray
    weight: float

    @property
    def norm_mm(self) -> float:
        return float(np.linalg.norm(self.residual_mm))

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "index": self.index,
            "residual_mm": self.residual_mm.tolist(),
            "norm_mm": self.norm_mm,
            "weight": float(self.weight),
        }


@dataclass
class SolveResult:
    """cam2tool and everything needed to trust it. Angles deg, lengths mm."""

    method: str
    cam2tool: np.ndarray
    rotation_sigma_deg: np.ndarray  # (3,) 1σ of the small rotation about tool x, y, z
    translation_sigma_mm: np.ndarray  # (3,) 1σ of T
    touch_residuals: list[TouchResidual]
    camera_rms_mm: float  # RMS of the camera-point residuals (lsq), per axis
    stations_used: list[str]
    diagnostics: list[Diagnostic] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    options: dict[str, Any] = field(default_factory=dict)
    #: noise the solve used, 1σ per axis mm: camera_mm, robot_mm, touch_mm, source per
    #: component ("estimated" from the residuals or the "prior" setting), redundancy, prior
    noise: dict[str, Any] | None = None

    @property
    def R(self) -> np.ndarray:
        return self.cam2tool[:3, :3]

    @property
    def T(self) -> np.ndarray:
        return self.cam2tool[:3, 3]

    def camera_to_commanded(self) -> np.ndarray:
        """(4, 4) map of raw camera points to tool offsets in *commanded* axes (mm).

        Without corrections it is ``cam2tool``. With the systematic-error corrections of
        :class:`calib_core.systematics.Corrections` (sensor scale s, gantry axis matrix A) it is
        the affine ``[A⁻¹·R/s, A⁻¹·T]``, so that ``commanded point = M·c + tcp`` holds for the
        raw camera points and TCPs the controller reports (what /transform and eq. 21 need).
        """
        corr = self.options.get("corrections")
        if not corr:
            return self.cam2tool.copy()
        s = 1.0 + corr["sensor_scale_ppm"] * 1e-6
        A_inv = np.linalg.inv(np.asarray(corr["axis_matrix"], dtype=float))
        M = np.eye(4)
        M[:3, :3] = A_inv @ self.R / s
        M[:3, 3] = A_inv @ self.T
        return M

    def quaternion_wxyz(self) -> np.ndarray:
        return quat_from_rotation(nearest_rotation(self.R))

    def euler_zyx_deg(self) -> np.ndarray:
        return euler_from_rotation(nearest_rotation(self.R), "ZYX_intrinsic")

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "cam2tool": self.cam2tool.tolist(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "quaternion_wxyz": self.quaternion_wxyz().tolist(),
            "euler_deg": {
                "convention": "ZYX_intrinsic (R = Rz(a)·Ry(b)·Rx(c)), [a, b, c]",
                "angles": self.euler_zyx_deg().tolist(),
            },
            "rotation_sigma_deg": self.rotation_sigma_deg.tolist(),
            "translation_sigma_mm": self.translation_sigma_mm.tolist(),
            "touch_residuals": [t.to_dict() for t in self.touch_residuals],
            "camera_rms_mm": self.camera_rms_mm,
            "stations_used": self.stations_used,
            "diagnostics": [d.to_dict() for d in self.diagnostics],
            "warnings": self.warnings,
            "options": self.options,
            "camera_to_commanded": self.camera_to_commanded().tolist(),
            "noise": self.noise,
        }


# ---------------------------------------------------------------------------------------------
# input checks shared by both methods


def _check_inputs(
    stations: list[StationObservation], touches: list[TouchObservation]
) -> tuple[list[StationObservation], list[TouchObservation]]:
    if len(stations) < 3:
        raise DegenerateDataError(
            message_code="err_solve_few_stations", params={"n": str(len(stations))},
            hint_code="hint_solve_capture_three", stations=[s.name for s in stations],
        )
    n = {s.centres_cam.shape[0] for s in stations}
    if len(n) != 1:
        raise InvalidInputError(message_code="err_solve_circle_counts",
                                params={"counts": str(sorted(n))})
    if not touches:
        raise DegenerateDataError(message_code="err_solve_no_touch",
                                  hint_code="hint_solve_touch_corner")
    count = n.pop()
    vis = [s.visible for s in stations]
    for s, v in zip(stations, vis, strict=True):
        if v.sum() < 3:
            raise DegenerateDataError(
                message_code="err_solve_station_few_points",
                params={"station": s.name, "n": str(int(v.sum()))},
                hint_code="hint_solve_recapture_lit", hint_params={"station": s.name},
                station=s.name,
            )
    for t in touches:
        if not 0 <= t.index < count:
            raise InvalidInputError(message_code="err_touch_off_board",
                                    params={"touch": t.label, "index": str(t.index)})
        if not np.all(np.isfinite(t.base)):
            raise InvalidInputError(message_code="err_touch_not_finite",
                                    params={"touch": t.label})
        if not any(v[t.index] for v in vis):
            raise DegenerateDataError(
                message_code="err_solve_touch_unseen", params={"touch": t.label},
                hint_code="hint_solve_touch_in_view", hint_params={"touch": t.label},
                touch=t.label,
            )
    return stations, touches


def _check_moves(stations: list[StationObservation]) -> list[Diagnostic]:
    """Moves must span ≥ 2 directions and be long enough; returns informative diagnostics."""
    tcps = np.array([s.tcp for s in stations])
    moves = tcps[1:] - tcps[0]
    lengths = np.linalg.norm(moves, axis=1)
    diags: list[Diagnostic] = []
    short = [stations[i + 1].name for i, length in enumerate(lengths) if length < MIN_MOVE_MM]
    if short:
        raise DegenerateDataError(
            message_code="err_solve_short_moves",
            params={"stations": short, "mm": f"{MIN_MOVE_MM:g}", "reference": stations[0].name},
            hint_code="hint_solve_move_more", stations=short,
        )
    centred = tcps - tcps.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    u = moves / lengths[:, None]
    cos = np.abs(u @ u.T)  # all pairs of moves at once (S² small dot products)
    best = float(np.degrees(np.arccos(np.clip(cos.min(), -1, 1)))) if len(u) > 1 else 0.0
    if sv[1] < 1e-3 * sv[0] or best < MIN_MOVE_ANGLE_DEG:
        raise DegenerateDataError(
            message_code="err_solve_parallel_moves", params={"deg": f"{best:.1f}"},
            hint_code="hint_solve_move_x_and_y", angle_deg=best,
        )
    diags.append(
        Diagnostic(
            "move_angle",
            "info",
            "",  # rendered from the catalog
            best,
            {"params": {"deg": f"{best:.1f}"}},
        )
    )
    return diags


def _common_circles(a: StationObservation, b: StationObservation) -> np.ndarray:
    idx = np.flatnonzero(a.visible & b.visible)
    if len(idx) < 3:
        raise DegenerateDataError(
            message_code="err_solve_shared_circles",
            params={"a": a.name, "b": b.name, "n": str(len(idx))},
            hint_code="hint_solve_whole_board", stations=[a.name, b.name],
        )
    return idx


# ---------------------------------------------------------------------------------------------
# paper method (eq. 9–13, 15, 20)


def solve_paper(
    stations: list[StationObservation], touches: list[TouchObservation]
) -> SolveResult:
    """Faithful reproduction of Cheng, Pan & Yuan 2021 (see module docstring)."""
    stations, touches = _check_inputs(stations, touches)
    diags = _check_moves(stations[:3])
    p0, px, py = stations[0], stations[1], stations[2]
    # eq. 15 gives the circles' displacement x_b − x_a; the camera itself moved the opposite way,
    # so the camera-side translation T_B is its negative (else R is off by 180° about M_B's normal).
    t_b = []
    for s in (px, py):
        idx = _common_circles(p0, s)
        disp = -(s.centres_cam[idx] - p0.centres_cam[idx])
        mean, _ = danish_mean(disp)
        t_b.append(mean)
    t_a = [px.tcp - p0.tcp, py.tcp - p0.tcp]

    def basis(v1, v2):  # eq. 9–10
        p1 = v1 / np.linalg.norm(v1)
        p2 = v2 / np.linalg.norm(v2)
        return np.column_stack([p1, p2, np.cross(p1, p2)])

    m_a, m_b = basis(*t_a), basis(*t_b)
    R = m_a @ np.linalg.inv(m_b)  # eq. 11: not orthogonalized, as in the paper
    # eq. 12–13 at P0 for every touched circle seen there, Danish mean over them (§3.3)
    seen = [t for t in touches if p0.visible[t.index]]
    if not seen:
        raise DegenerateDataError(message_code="err_solve_touch_not_at_p0",
                                  params={"station": p0.name},
                                  hint_code="hint_solve_touched_in_view")
    t_i = np.array([(t.base - p0.tcp) - R @ p0.centres_cam[t.index] for t in seen])
    T, w = danish_mean(t_i)
    cam2tool = transform_from(R, T)
    residuals = [
        TouchResidual(t.label, t.index, t_i[i] - T, float(w[i])) for i, t in enumerate(seen)
    ]
    orth = float(np.abs(R @ R.T - np.eye(3)).max())
    diags.append(
        Diagnostic(
            "rotation_orthogonality",
            "info",
            "",  # rendered from the catalog
            orth,
            {"params": {"value": f"{orth:.1e}"}},
        )
    )
    result = SolveResult(
        method="paper",
        cam2tool=cam2tool,
        rotation_sigma_deg=np.full(3, np.nan),
        translation_sigma_mm=np.full(3, np.nan),
        touch_residuals=residuals,
        camera_rms_mm=float("nan"),
        stations_used=[p0.name, px.name, py.name],
        diagnostics=diags,
    )
    check_determined(result)
    # the paper gives no σ; its touches' own scatter still tells when T is not determined
    if w.sum() > 1.5:
        spread = np.sqrt((w[:, None] * (t_i - T) ** 2).sum(axis=0) / (w.sum() - 1) / w.sum())
        if spread.max() > MAX_SIGMA_MM:
            raise UncertainSolutionError(
                what="translation", value=float(spread.max()), limit=MAX_SIGMA_MM,
                reason=_uncertainty_reason(result), unit="mm")
    return result


# ---------------------------------------------------------------------------------------------
# lsq method


def procrustes_rotation(
    stations: list[StationObservation], weights: np.ndarray | None = None
) -> np.ndarray:
    """R minimizing Σ w |R·(c_sk − c̄_k) + (t_s − t̄_k)|² over all stations and circles.

    Centering each circle over the stations that see it is the all-pairs displacement
    least squares. ``weights`` is (S, N) or None. Returns a proper rotation (det = +1).
    """
    C = np.array([s.centres_cam for s in stations])  # (S, N, 3)
    tcp = np.array([s.tcp for s in stations])  # (S, 3)
    return _procrustes(C, tcp, np.all(np.isfinite(C), axis=2), weights)


def _procrustes(C, tcp, vis, weights=None) -> np.ndarray:
    """:func:`procrustes_rotation` of centres C (S, N, 3, NaN = not seen), TCPs (S, 3)."""
    W = vis.astype(float) if weights is None else np.where(vis, weights, 0.0)
    wsum = W.sum(axis=0)  # (N,)
    use = wsum > 0
    Cz = np.where(vis[..., None], C, 0.0)
    cbar = (W[..., None] * Cz).sum(axis=0) / np.maximum(wsum, 1e-300)[:, None]  # (N, 3)
    tbar = (W.T @ tcp) / np.maximum(wsum, 1e-300)[:, None]  # (N, 3)
    a = Cz - cbar[None]  # camera displacement from circle mean
    b = -(tcp[:, None, :] - tbar[None])  # minus the robot displacement
    Wm = W * use[None]
    M = (Wm[..., None] * b).reshape(-1, 3).T @ a.reshape(-1, 3)  # Σ w b aᵀ
    U, S, Vt = np.linalg.svd(M)
    if S[1] < 1e-9 * max(S[0], 1e-300):
        raise DegenerateDataError(message_code="err_solve_one_direction",
                                  hint_code="hint_solve_move_along_x_y")
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def solve_lsq(
    stations: list[StationObservation],
    touches: list[TouchObservation],
    *,
    noise: NoiseModel | None = None,
    refine: bool = True,
) -> SolveResult:
    """Default solver (see module docstring). Any N ≥ 3 stations with ≥ 2 non-parallel moves.

    Raises
    ------
    DegenerateDataError
        As :func:`solve`; also :class:`UncertainSolutionError` when the data do not determine
        the answer (1σ over 1 mm / 1°, or |T| over 2 m).
    """
    noise = noise or NoiseModel()
    stations, touches = _check_inputs(stations, touches)
    diags = _check_moves(stations)
    Cn = np.array([s.centres_cam for s in stations])  # (S, N, 3), NaN = not seen
    vis = np.all(np.isfinite(Cn), axis=2)
    n_multi = int((vis.sum(axis=0) >= 2).sum())
    if n_multi < 3:
        raise DegenerateDataError(message_code="err_solve_multi_seen", params={"n": str(n_multi)},
                                  hint_code="hint_solve_whole_board")
    C = np.where(vis[..., None], Cn, 0.0)
    tcps = np.array([s.tcp for s in stations])

    # 1) rotation: Procrustes over all displacements, Huber re-weighting against bad lifts
    R = _procrustes(Cn, tcps, vis)
    w_cam = vis.astype(float)
    displacement_residuals = _displacements(Cn, tcps, vis)
    for _ in range(2):
        resid = displacement_residuals(R)
        scale = _mad_scale(resid[vis], floor=1e-6)
        w_cam = np.where(vis, huber_weights(resid / scale, 2.5), 0.0)
        R = _procrustes(Cn, tcps, vis, w_cam)

    # 2) translation: every touched circle at every station that sees it, robust per axis
    touch_k = np.array([t.index for t in touches])
    touch_base = np.array([t.base for t in touches])
    seen_t = vis[:, touch_k]  # (S, J): station s sees touched circle j
    per_touch = np.where(seen_t[..., None], touch_base[None] - tcps[:, None]
                         - C[:, touch_k] @ R.T, 0.0).sum(axis=0) / seen_t.sum(axis=0)[:, None]
    T, w_touch = _robust_mean_per_axis(per_touch, noise.touch_mm)
    w_touch = _keep_two_per_axis(w_touch, per_touch - T)
    touch_res = per_touch - T
    resid = displacement_residuals(R)
    sigma = {
        "camera": noise.camera_mm or max(_mad_scale(resid[vis]) / np.sqrt(3), SIGMA_FLOOR_MM),
        "robot": noise.robot_mm,
        "touch": noise.touch_mm,
    }
    source = {"camera": "estimated" if noise.camera_mm is None else "prior",
              "robot": "prior", "touch": "prior"}
    redundancy = {g: float("nan") for g in sigma}
    sig_R = np.full(3, np.nan)
    sig_T = np.full(3, np.nan)

    # 3) joint refinement of R, T, true TCPs and circle positions (calib_core/joint.py); robust
    #    weights and variance components re-estimated from its residuals until they settle
    if refine:
        # groups held at their prior: the camera when its σ is given; a group whose redundancy
        # stays below MIN_REDUNDANCY once the iteration settled (then solved again without it)
        fixed = {"camera"} if noise.camera_mm is not None else set()
        if not noise.estimate:
            fixed |= {"robot", "touch"}
        layout = JointProblem(C, vis, tcps, touch_k, touch_base, w_cam, w_touch,
                              sigma["camera"], sigma["robot"], sigma["touch"])
        for _attempt in range(2):
            for it in range(MAX_REWEIGHT):
                prob = layout if it == 0 and _attempt == 0 else layout.reweighted(
                    w_cam, w_touch, sigma["camera"], sigma["robot"], sigma["touch"])
                R, theta, H, theta_d, PD = prob.optimize_rotation(R)
                T = theta[0]
                cam_res, rob_res, touch_res = prob.residuals(R, theta)
                if it == MAX_REWEIGHT - 1:
                    break
                new_sigma = dict(sigma)
                if noise.estimate:
                    h_cam, h_rob, h_touch = prob.leverages(H, theta_d, PD)
                    groups = {
                        "camera": (prob.w_cam_obs[:, None] * cam_res**2, 1 - h_cam,
                                   np.repeat(prob.w_cam_obs[:, None], 3, axis=1)),
                        "robot": (rob_res**2, 1 - h_rob, np.ones_like(rob_res)),
                        "touch": (w_touch * touch_res**2, 1 - h_touch, w_touch),
                    }
                    for g, (wv2, red, w) in groups.items():
                        if g in fixed:
                            continue
                        use = w >= 0.5  # rows the robust weights dropped carry no redundancy
                        redundancy[g] = float(red[use].sum())
                        if redundancy[g] > 0.5:  # Förstner: σ² ← Σ w·v² / r
                            new_sigma[g] = max(float(np.sqrt(wv2[use].sum() / redundancy[g])),
                                               SIGMA_FLOOR_MM)
                            source[g] = "estimated"
                elif noise.camera_mm is None:
                    cam_norm = np.linalg.norm(cam_res, axis=1)
                    new_sigma["camera"] = max(_mad_scale(cam_norm) / np.sqrt(3), SIGMA_FLOOR_MM)
                scale_t = _mad_scale(touch_res, floor=3 * new_sigma["touch"])
                w_touch_new = _keep_two_per_axis(danish_weights(touch_res / scale_t, 1.5),
                                                 touch_res)
                cam_norm = np.linalg.norm(cam_res, axis=1)
                w_cam_new = np.zeros_like(w_cam)
                w_cam_new[prob.cam_s, prob.circles[prob.cam_col]] = huber_weights(
                    cam_norm / (new_sigma["camera"] * np.sqrt(3)), 2.5)
                done = bool((np.abs(w_touch_new - w_touch) <= 1e-4 + 1e-5 * np.abs(w_touch)
                             ).all()) and all(
                    abs(new_sigma[g] - sigma[g]) < SIGMA_RTOL * sigma[g] for g in sigma)
                w_touch, w_cam, sigma = w_touch_new, w_cam_new, new_sigma
                if done:  # the weights of this fit are (to 1e-4 / 2 %) the re-estimated ones
                    break
            weak = {g for g in ("robot", "touch") if g not in fixed
                    and not redundancy[g] >= MIN_REDUNDANCY[g]}
            if not weak:
                break
            for g in weak:  # too little redundancy to estimate: back to the setting
                sigma[g], source[g] = getattr(noise, f"{g}_mm"), "prior"
            fixed |= weak
        chi2 = (float((prob.w_cam_obs[:, None] * cam_res**2).sum()) / sigma["camera"] ** 2
                + float((rob_res**2).sum()) / sigma["robot"] ** 2
                + float((w_touch * touch_res**2).sum()) / sigma["touch"] ** 2)
        dof = 3 * (prob.n_cam + prob.S + len(touches)) - 3 * (1 + prob.S + prob.K) - 3
        s2 = max(chi2 / max(dof, 1), 1.0)
        # an estimated σ² from r degrees of freedom is itself uncertain: widen the covariance
        # by the Student-t variance factor r/(r − 2) of each estimated group (≈ 1 for the
        # camera, 1.3–1.7 for robot and touches of the 3-station plan), else 1σ under-covers
        infl = {g: (_t_variance_factor(redundancy[g]) if source[g] == "estimated" else 1.0)
                for g in sigma}
        cov_prob = prob
        if any(f > 1.0 + 1e-3 for f in infl.values()):
            cov_prob = layout.reweighted(w_cam, w_touch,
                                         *(sigma[g] * np.sqrt(infl[g]) for g in GROUPS))
        _, theta_c, H_c, theta_d_c, _ = cov_prob.optimize_rotation(R, iters=0)
        cov_w, cov_T = cov_prob.covariance(R, theta_c, H_c, theta_d_c, s2)
        sig_R = np.degrees(np.sqrt(np.diag(cov_w)))
        sig_T = np.sqrt(np.diag(cov_T))
    noise_out = {
        "camera_mm": float(sigma["camera"]),
        "robot_mm": float(sigma["robot"]),
        "touch_mm": float(sigma["touch"]),
        "source": source,
        "redundancy": redundancy,
        "prior": {"robot_mm": noise.robot_mm, "touch_mm": noise.touch_mm,
                  "camera_mm": noise.camera_mm},
    }
    diags.extend(_noise_findings(noise_out))
    cam2tool = transform_from(R, T)
    residuals = [
        TouchResidual(t.label, t.index, touch_res[i], float(w_touch[i].min()))
        for i, t in enumerate(touches)
    ]
    result = SolveResult(
        method="lsq",
        cam2tool=cam2tool,
        rotation_sigma_deg=sig_R,
        translation_sigma_mm=sig_T,
        touch_residuals=residuals,
        camera_rms_mm=float(sigma["camera"]),
        stations_used=[s.name for s in stations],
        diagnostics=diags,
        options={"noise": {"robot_mm": noise.robot_mm, "touch_mm": noise.touch_mm,
                           "camera_mm": noise.camera_mm}, "refine": refine},
        noise=noise_out,
    )
    check_determined(result)
    return result


def _t_variance_factor(r: float) -> float:
    """r/(r − 2): variance of Student's t with r dof (capped at 2 for r < 4)."""
    return 2.0 if not r >= 4 else r / (r - 2)


def _keep_two_per_axis(w, res):
    """Never let the robust weights drop an axis below two touches (or all, if fewer).

    Danish weights are per axis; if fewer than two touches keep weight ≥ 0.5 on an axis, the
    two closest to the current estimate on that axis get full weight back, so no axis of the
    circle positions is left without touch information (the 718 km case).
    """
    w = np.array(w, dtype=float)
    need = min(2, len(w))
    for a in range(w.shape[1]):
        if (w[:, a] >= 0.5).sum() < need:
            keep = np.argsort(np.abs(res[:, a]))[:need]
            w[keep, a] = 1.0
    return w


#: the setting each noise group's warning asks to correct (session meta / API field name)
NOISE_FIELDS = {"touch": "touch_sigma_mm", "robot": "robot_repeatability_mm"}


def _noise_findings(noise: dict) -> list[Diagnostic]:
    """A warning per component whose estimate and setting differ by more than 2×."""
    out = []
    for g in ("touch", "robot"):
        prior = noise["prior"][f"{g}_mm"]
        est = noise[f"{g}_mm"]
        if noise["source"][g] != "estimated" or not prior:
            continue
        if est > NOISE_MISMATCH * prior or est < prior / NOISE_MISMATCH:
            m, p = f"{est:.3f}", f"{prior:.3f}"
            setting = "--touch-sigma" if g == "touch" else "--robot-repeatability"
            out.append(Diagnostic(
                f"noise_{g}_mismatch", "warning", "", est,  # rendered from the catalog
                {"params": {"measured": m, "setting": p, "flag": setting},
                      # the setting's field name (session meta / API / wizard set-up): the
                      # wizard names its set-up field instead of the CLI flag
                      "setting_mm": prior, "setting_field": NOISE_FIELDS[g]}))
    return out


def check_determined(result: SolveResult) -> None:
    """Refuse a result the data do not determine (never a confident wrong number).

    Raises
    ------
    UncertainSolutionError
        A 1σ over 1 mm or 1°, a non-finite number, or a translation longer than 2 m.
    """
    T = result.T
    sig_R, sig_T = result.rotation_sigma_deg, result.translation_sigma_mm
    finite_sig = not (np.all(np.isnan(sig_R)) and np.all(np.isnan(sig_T)))  # paper: no σ
    if not np.all(np.isfinite(result.cam2tool)) or (
            finite_sig and not (np.all(np.isfinite(sig_R)) and np.all(np.isfinite(sig_T)))):
        raise UncertainSolutionError(
            what="not_finite", value=float("nan"), limit=float("nan"),
            reason=_uncertainty_reason(result))
    if finite_sig and (sig_T.max() > MAX_SIGMA_MM or sig_R.max() > MAX_SIGMA_DEG):
        if sig_T.max() / MAX_SIGMA_MM >= sig_R.max() / MAX_SIGMA_DEG:
            what, value, limit, unit = "translation", float(sig_T.max()), MAX_SIGMA_MM, "mm"
        else:
            what, value, limit, unit = "rotation", float(sig_R.max()), MAX_SIGMA_DEG, "°"
        raise UncertainSolutionError(
            what=what, value=value, limit=limit,
            reason=_uncertainty_reason(result), unit=unit)
    norm = float(np.linalg.norm(T))
    if norm > MAX_TRANSLATION_MM:
        raise UncertainSolutionError(
            what="translation_length", value=norm, limit=MAX_TRANSLATION_MM,
            reason=_uncertainty_reason(result),
            unit="mm")


def _big(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 1e4 else f"{x:.2e}"


def _uncertainty_reason(result: SolveResult) -> dict[str, Any]:
    """The likeliest cause of an undetermined result, as a sentence."""
    if result is None:
        return {"code": "uncertain_geometry", "params": {}, "message": _GEOMETRY_REASON}
    worst = max((t.norm_mm for t in result.touch_residuals), default=0.0)
    noise = result.noise or {}
    if worst > 1.0:
        v = f"{worst:.3g}"
        return {"code": "uncertain_touches_disagree", "params": {"mm": v}, "message":
                f"the touches disagree with the camera by up to {v} mm: check the corner names "
                "(A–D as printed on the board, not mirrored), the touched circles and the units"}
    if noise.get("robot_mm", 0.0) > 1.0:
        v = f"{noise['robot_mm']:.3g}"
        return {"code": "uncertain_tcps_disagree", "params": {"mm": v}, "message":
                f"the station TCPs disagree with what the camera saw by about {v} mm: check "
                "the TCP of each station (axis order, signs, units)"}
    return {"code": "uncertain_geometry", "params": {}, "message": _GEOMETRY_REASON}


_GEOMETRY_REASON = ("the stations and touches do not pin it down: move farther, in both X and "
                    "Y, and touch all four corners")


def _displacement_residuals(Cn, tcps, R, vis):
    """|R·(c_sk − c̄_k) + (t_s − t̄_k)| per observation (S, N), mm; 0 where not seen."""
    return _displacements(Cn, tcps, vis)(R)


def _displacements(Cn, tcps, vis):
    """:func:`_displacement_residuals` as a function of R (the centring done once)."""
    W = vis.astype(float)
    wsum = np.maximum(W.sum(axis=0), 1)
    Cz = np.where(vis[..., None], Cn, 0.0)
    cbar = Cz.sum(axis=0) / wsum[:, None]
    tbar = (W.T @ tcps) / wsum[:, None]
    c_centred = Cz - cbar
    t_centred = tcps[:, None, :] - tbar[None]
    return lambda R: np.where(vis, np.linalg.norm(c_centred @ R.T + t_centred, axis=2), 0.0)


def _mad_scale(v, floor: float = 0.0) -> float:
    """:func:`calib_core.robust.robust_scale` of finite values (the same number, from one
    ``np.partition`` instead of ``np.median``'s wrappers: the solve calls it in its loop)."""
    v = np.abs(np.asarray(v, dtype=float)).ravel()
    n = v.size
    if n == 0:
        return floor
    h = n // 2
    if n % 2:
        med = np.partition(v, h)[h]
    else:
        part = np.partition(v, (h - 1, h))
        med = (part[h - 1] + part[h]) / 2
    return max(MAD_TO_SIGMA * float(med), floor)


def _robust_mean_per_axis(x, prior_sigma):
    """Danish IRLS mean per axis; the scale never drops below 3× the prior σ (few samples).

    The axes are iterated together (each stops when its mean moves less than 1e-12 mm), with
    the same arithmetic per axis as one axis at a time.
    """
    X = np.ascontiguousarray(np.asarray(x, dtype=float).T)  # (axes, samples)
    n_ax = X.shape[0]
    m = np.median(X, axis=1)
    mean = np.empty(n_ax)
    w = np.empty_like(X)
    active = np.ones(n_ax, dtype=bool)
    floor = 3 * prior_sigma
    for _ in range(50):
        d = X - m[:, None]
        scale = np.maximum(MAD_TO_SIGMA * np.median(np.abs(d), axis=1), floor)
        wa = danish_weights(d / scale[:, None], 1.5)
        m_new = (wa * X).sum(axis=1) / wa.sum(axis=1)
        settled = active & (np.abs(m_new - m) < 1e-12)
        w[active] = wa[active]
        mean[settled] = m[settled]
        active &= ~settled
        if not active.any():
            break
        m = np.where(active, m_new, m)
    mean[active] = m[active]
    return mean, w.T


def solve(
    stations: list[StationObservation],
    touches: list[TouchObservation],
    *,
    method: Method = "lsq",
    noise: NoiseModel | None = None,
) -> SolveResult:
    """Solve cam2tool with the named method. See the module docstring for the model.

    Parameters
    ----------
    stations : ≥ 3 stations, the first is P0; centres in the camera frame (mm), board order.
    touches : touched circles with their base coordinates (mm).
    method : ``"lsq"`` (default) or ``"paper"``.

    Raises
    ------
    DegenerateDataError
        Fewer than 3 stations, parallel or short moves, no touch, a touched circle never seen.
    InvalidInputError
        Malformed observations.
    """
    if method == "paper":
        return solve_paper(stations, touches)
    if method == "lsq":
        try:
            return solve_lsq(stations, touches, noise=noise)
        except np.linalg.LinAlgError:  # a singular system: the data do not determine it
            raise UncertainSolutionError(
                what="not_finite", value=float("nan"), limit=float("nan"),
                reason=_uncertainty_reason(None)) from None
    raise InvalidInputError(message_code="err_solve_method", params={"method": repr(method)},
                            hint_code="hint_solve_method", field="method")


__all__ = [
    "Diagnostic",
    "NoiseModel",
    "SolveResult",
    "StationObservation",
    "TouchObservation",
    "TouchResidual",
    "UncertainSolutionError",
    "check_determined",
    "procrustes_rotation",
    "solve",
    "solve_lsq",
    "solve_paper",
    "skew",
]
