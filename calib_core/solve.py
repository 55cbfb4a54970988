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
  linear). 1σ uncertainties come from its covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .errors import DegenerateDataError, InvalidInputError
from .robust import danish_mean, danish_weights, huber_weights, robust_scale
from .transforms import (
    euler_from_rotation,
    nearest_rotation,
    quat_from_rotation,
    rotation_from_rotvec,
    skew,
    transform_from,
)

Method = Literal["paper", "lsq"]
MIN_MOVE_MM = 10.0
MIN_MOVE_ANGLE_DEG = 20.0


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
                f"station {self.name}: centres must be (N, 3), got {self.centres_cam.shape}",
                station=self.name,
            )
        if not np.all(np.isfinite(self.tcp)):
            raise InvalidInputError(f"station {self.name}: TCP is not finite", station=self.name)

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
    """1σ per axis, mm: robot repeatability, contact touch, camera centre (None = estimated)."""

    robot_mm: float = 0.01
    touch_mm: float = 0.02
    camera_mm: float | None = None


@dataclass
class Diagnostic:
    """One finding, with a plain sentence for the operator."""

    code: str
    severity: Literal["info", "warning", "error"]
    message: str
    value: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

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
        }


# ---------------------------------------------------------------------------------------------
# input checks shared by both methods


def _check_inputs(
    stations: list[StationObservation], touches: list[TouchObservation]
) -> tuple[list[StationObservation], list[TouchObservation]]:
    if len(stations) < 3:
        raise DegenerateDataError(
            f"{len(stations)} station(s) given; at least 3 are needed (P0, a move along X, "
            "a move along Y)",
            hint="capture P0, PX (moved along base X) and PY (moved along base Y)",
            stations=[s.name for s in stations],
        )
    n = {s.centres_cam.shape[0] for s in stations}
    if len(n) != 1:
        raise InvalidInputError(f"stations have different circle counts {sorted(n)}")
    if not touches:
        raise DegenerateDataError(
            "no touched circle: the translation cannot be determined",
            hint="touch at least one corner circle (A–D) with the TCP; four are recommended",
        )
    count = n.pop()
    for s in stations:
        if s.visible.sum() < 3:
            raise DegenerateDataError(
                f"station {s.name} sees only {int(s.visible.sum())} circle(s) with a 3D point",
                hint=f"capture {s.name} again with the whole board in view and lit",
                station=s.name,
            )
    for t in touches:
        if not 0 <= t.index < count:
            raise InvalidInputError(f"touch {t.label}: circle index {t.index} not on the board")
        if not np.all(np.isfinite(t.base)):
            raise InvalidInputError(f"touch {t.label}: base coordinates are not finite")
        if not any(s.visible[t.index] for s in stations):
            raise DegenerateDataError(
                f"touched circle {t.label} is not seen at any station",
                hint=f"make sure circle {t.label} is in view and on valid cloud points",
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
            f"station(s) {', '.join(short)} moved less than {MIN_MOVE_MM:g} mm from "
            f"{stations[0].name}: the rotation cannot be determined from such short moves",
            hint="move the gantry at least 10 mm (40 mm or more is better) and capture again",
            stations=short,
        )
    centred = tcps - tcps.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    u = moves / lengths[:, None]
    best = 0.0
    for i in range(len(u)):
        for j in range(i + 1, len(u)):
            ang = np.degrees(np.arccos(np.clip(abs(u[i] @ u[j]), -1, 1)))
            best = max(best, ang)
    if sv[1] < 1e-3 * sv[0] or best < MIN_MOVE_ANGLE_DEG:
        raise DegenerateDataError(
            f"the station moves are (nearly) parallel (largest angle between moves {best:.1f}°): "
            "the rotation about the move direction cannot be determined",
            hint="move once along base X and once along base Y from P0",
            angle_deg=best,
        )
    diags.append(
        Diagnostic(
            "move_angle",
            "info",
            f"The largest angle between two moves is {best:.1f}° (90° is best).",
            best,
            {"params": {"deg": f"{best:.1f}"}},
        )
    )
    return diags


def _common_circles(a: StationObservation, b: StationObservation) -> np.ndarray:
    idx = np.flatnonzero(a.visible & b.visible)
    if len(idx) < 3:
        raise DegenerateDataError(
            f"stations {a.name} and {b.name} share only {len(idx)} seen circle(s)",
            hint="keep the whole board in view at every station",
            stations=[a.name, b.name],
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
        raise DegenerateDataError(
            f"no touched circle is seen at {p0.name}", hint="keep the touched corners in view"
        )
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
            f"The paper's R is not forced to be a rotation: |R·Rᵀ − I| = {orth:.1e}.",
            orth,
            {"params": {"value": f"{orth:.1e}"}},
        )
    )
    return SolveResult(
        method="paper",
        cam2tool=cam2tool,
        rotation_sigma_deg=np.full(3, np.nan),
        translation_sigma_mm=np.full(3, np.nan),
        touch_residuals=residuals,
        camera_rms_mm=float("nan"),
        stations_used=[p0.name, px.name, py.name],
        diagnostics=diags,
    )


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
    vis = np.all(np.isfinite(C), axis=2)
    W = vis.astype(float) if weights is None else np.where(vis, weights, 0.0)
    wsum = W.sum(axis=0)  # (N,)
    use = wsum > 0
    Cz = np.where(vis[..., None], C, 0.0)
    cbar = (W[..., None] * Cz).sum(axis=0) / np.maximum(wsum, 1e-300)[:, None]  # (N, 3)
    tbar = (W.T @ tcp) / np.maximum(wsum, 1e-300)[:, None]  # (N, 3)
    a = Cz - cbar[None]  # camera displacement from circle mean
    b = -(tcp[:, None, :] - tbar[None])  # minus the robot displacement
    Wm = W * use[None]
    M = np.einsum("sn,sni,snj->ij", Wm, b, a)  # Σ w b aᵀ
    U, S, Vt = np.linalg.svd(M)
    if S[1] < 1e-9 * max(S[0], 1e-300):
        raise DegenerateDataError(
            "the camera-side displacements span only one direction: rotation undetermined",
            hint="move along base X and along base Y",
        )
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


class _JointProblem:
    """Whitened joint least squares for a fixed R; unknowns per axis: [T, t_1..t_S, b_1..b_K].

    Rows: camera observations (R·c_sk + T + t_s − b_k)·√w/σ_c, robot (t_s − t̂_s)/σ_r and
    touches (b_k − b̂_k)·√w_ka/σ_t. All but the touch rows are the same for x, y and z; touch
    weights are per axis, because a bad contact touch is usually off along one jog axis.
    For a fixed R the problem is linear, so R alone is optimized (variable projection).
    """

    def __init__(self, C, vis, tcps, touch_k, touch_base, w_cam, w_touch, noise, sigma_c):
        S = C.shape[0]
        self.C, self.S = C, S
        self.circles = np.flatnonzero(vis.any(axis=0))
        col_of = -np.ones(C.shape[1], dtype=int)
        col_of[self.circles] = np.arange(len(self.circles))
        K = len(self.circles)
        self.cam_s, self.cam_k = np.nonzero(vis)
        n_cam = len(self.cam_s)
        self.n_cam = n_cam
        n_rows = n_cam + S + len(touch_k)
        A = np.zeros((n_rows, 1 + S + K))
        self.cam_scale = np.sqrt(w_cam[self.cam_s, self.cam_k]) / sigma_c
        r = np.arange(n_cam)
        A[r, 0] = self.cam_scale
        A[r, 1 + self.cam_s] = self.cam_scale
        A[r, 1 + S + col_of[self.cam_k]] = -self.cam_scale
        y = np.zeros((n_rows, 3))
        rob = n_cam + np.arange(S)
        A[rob, 1 + np.arange(S)] = 1.0 / noise.robot_mm
        y[rob] = tcps / noise.robot_mm
        self.touch_rows = n_cam + S + np.arange(len(touch_k))
        self.touch_cols = 1 + S + col_of[touch_k]
        ts = np.sqrt(w_touch) / noise.touch_mm  # (n_touch, 3)
        y[self.touch_rows] = touch_base * ts
        self.A = []
        self.Q = []
        self.Rf = []
        for axis in range(3):
            if axis and np.array_equal(ts[:, axis], ts[:, axis - 1]):
                # same touch weights as the previous axis (the usual case): same factorization
                self.A.append(self.A[-1])
                self.Q.append(self.Q[-1])
                self.Rf.append(self.Rf[-1])
                continue
            Aa = A.copy()
            Aa[self.touch_rows, self.touch_cols] = ts[:, axis]
            q, rf = np.linalg.qr(Aa)
            self.A.append(Aa)
            self.Q.append(q)
            self.Rf.append(rf)
        self.y_fixed = y

    def rhs(self, R):
        y = self.y_fixed.copy()
        rc = self.C[self.cam_s, self.cam_k] @ R.T
        y[: self.n_cam] = -rc * self.cam_scale[:, None]
        return y, rc

    def project(self, M):
        """Residual-maker P = I − A A⁺, per axis column of M (rows, 3)."""
        if self.Q[0] is self.Q[1] is self.Q[2]:
            q = self.Q[0]
            return M - q @ (q.T @ M)
        out = np.empty_like(M)
        for a in range(3):
            q = self.Q[a]
            out[:, a] = M[:, a] - q @ (q.T @ M[:, a])
        return out

    def d_rhs(self, rc):
        """∂y/∂ω_j for R ← exp([ω])·R, as a list of three (rows, 3) arrays."""
        out = []
        x, y, z = (rc * -self.cam_scale[:, None]).T
        zero = np.zeros_like(x)
        for cols in ((zero, -z, y), (z, zero, -x), (-y, x, zero)):  # e_j × (R c)
            dy = np.zeros_like(self.y_fixed)
            dy[: self.n_cam] = np.column_stack(cols)
            out.append(dy)
        return out

    def linear_solution(self, y):
        return np.stack(
            [np.linalg.solve(self.Rf[a], self.Q[a].T @ y[:, a]) for a in range(3)], axis=1
        )

    def optimize_rotation(self, R, iters: int = 10):
        for _ in range(iters):
            y, rc = self.rhs(R)
            res = self.project(y).ravel()
            J = np.column_stack([self.project(d).ravel() for d in self.d_rhs(rc)])
            step = np.linalg.lstsq(J, -res, rcond=None)[0]
            R = rotation_from_rotvec(step) @ R
            if np.linalg.norm(step) < 1e-11:
                break
        return R

    def covariance(self, R, theta, y):
        """(Σ_ω (3, 3) rad², Σ_T (3, 3) mm²), scaled by max(1, χ²/dof)."""
        res = y - np.stack([self.A[a] @ theta[:, a] for a in range(3)], axis=1)
        n_par = 3 * self.A[0].shape[1] + 3
        s2 = max(float((res**2).sum()) / max(res.size - n_par, 1), 1.0)
        _, rc = self.rhs(R)
        D = self.d_rhs(rc)
        PD = [self.project(d) for d in D]
        info = np.array([[float((PD[i] * D[j]).sum()) for j in range(3)] for i in range(3)])
        cov_w = s2 * np.linalg.inv(info)
        var_T = np.zeros(3)
        G = np.zeros((3, 3))  # ∂T/∂ω through the linear part
        for a in range(3):
            AtA_inv = np.linalg.inv(self.A[a].T @ self.A[a])
            var_T[a] = s2 * AtA_inv[0, 0]
            pinv_row = AtA_inv[0] @ self.A[a].T
            for j in range(3):
                G[a, j] = pinv_row @ D[j][:, a]
        cov_T = np.diag(var_T) + G @ cov_w @ G.T
        return cov_w, cov_T, res


def solve_lsq(
    stations: list[StationObservation],
    touches: list[TouchObservation],
    *,
    noise: NoiseModel | None = None,
    refine: bool = True,
) -> SolveResult:
    """Default solver (see module docstring). Any N ≥ 3 stations with ≥ 2 non-parallel moves."""
    noise = noise or NoiseModel()
    stations, touches = _check_inputs(stations, touches)
    diags = _check_moves(stations)
    Cn = np.array([s.centres_cam for s in stations])  # (S, N, 3), NaN = not seen
    vis = np.all(np.isfinite(Cn), axis=2)
    n_multi = int((vis.sum(axis=0) >= 2).sum())
    if n_multi < 3:
        raise DegenerateDataError(
            f"only {n_multi} circle(s) are seen at two or more stations",
            hint="keep the whole board in view at every station",
        )
    C = np.where(vis[..., None], Cn, 0.0)
    tcps = np.array([s.tcp for s in stations])
    S, N = vis.shape

    # 1) rotation: Procrustes over all displacements, Huber re-weighting against bad lifts
    R = procrustes_rotation(stations)
    w_cam = vis.astype(float)
    for _ in range(2):
        resid = _displacement_residuals(Cn, tcps, R, vis)
        scale = robust_scale(resid[vis], floor=1e-6)
        w_cam = np.where(vis, huber_weights(resid / scale, 2.5), 0.0)
        obs = [StationObservation(s.name, s.tcp, Cn[i]) for i, s in enumerate(stations)]
        R = procrustes_rotation(obs, w_cam)

    # 2) translation: every touched circle at every station that sees it, robust per axis
    touch_k = np.array([t.index for t in touches])
    touch_base = np.array([t.base for t in touches])
    per_touch = np.array(
        [
            np.mean(t.base - tcps[vis[:, t.index]] - C[vis[:, t.index], t.index] @ R.T, axis=0)
            for t in touches
        ]
    )
    T, w_touch = _robust_mean_per_axis(per_touch, noise.touch_mm)
    touch_res = per_touch - T
    resid = _displacement_residuals(Cn, tcps, R, vis)
    sigma_c = noise.camera_mm or max(robust_scale(resid[vis]) / np.sqrt(3), 1e-4)
    sig_R = np.full(3, np.nan)
    sig_T = np.full(3, np.nan)

    # 3) joint refinement of R, T, true TCPs and circle positions; robust weights re-estimated
    if refine:
        for it in range(4):
            prob = _JointProblem(
                C, vis, tcps, touch_k, touch_base, w_cam, w_touch, noise, sigma_c
            )
            R = prob.optimize_rotation(R)
            y, _ = prob.rhs(R)
            theta = prob.linear_solution(y)
            T = theta[0]
            touch_res = touch_base - theta[prob.touch_cols]
            if it == 3:
                break
            scale_t = robust_scale(np.abs(touch_res).ravel(), floor=3 * noise.touch_mm)
            w_touch_new = danish_weights(touch_res / scale_t, 1.5)
            cam_res = np.stack([prob.A[a][: prob.n_cam] @ theta[:, a] for a in range(3)], 1)
            cam_res = (cam_res - y[: prob.n_cam]) / prob.cam_scale[:, None]
            cam_norm = np.linalg.norm(cam_res, axis=1)
            sigma_c_new = noise.camera_mm or max(robust_scale(cam_norm) / np.sqrt(3), 1e-4)
            w_cam_new = np.zeros_like(w_cam)
            w_cam_new[prob.cam_s, prob.cam_k] = huber_weights(
                cam_norm / (sigma_c_new * np.sqrt(3)), 2.5
            )
            done = (
                np.allclose(w_touch_new, w_touch, atol=1e-6)
                and abs(sigma_c_new - sigma_c) < 1e-3 * sigma_c
            )
            w_touch, w_cam, sigma_c = w_touch_new, w_cam_new, sigma_c_new
            if done:  # the weights of this fit are (to 1e-6) the re-estimated ones
                break
        cov_w, cov_T, _ = prob.covariance(R, theta, y)
        sig_R = np.degrees(np.sqrt(np.diag(cov_w)))
        sig_T = np.sqrt(np.diag(cov_T))
    cam2tool = transform_from(R, T)
    residuals = [
        TouchResidual(t.label, t.index, touch_res[i], float(w_touch[i].min()))
        for i, t in enumerate(touches)
    ]
    return SolveResult(
        method="lsq",
        cam2tool=cam2tool,
        rotation_sigma_deg=sig_R,
        translation_sigma_mm=sig_T,
        touch_residuals=residuals,
        camera_rms_mm=float(sigma_c),
        stations_used=[s.name for s in stations],
        diagnostics=diags,
        options={"noise": dict(noise.__dict__), "refine": refine},
    )


def _displacement_residuals(Cn, tcps, R, vis):
    """|R·(c_sk − c̄_k) + (t_s − t̄_k)| per observation (S, N), mm; 0 where not seen."""
    W = vis.astype(float)
    wsum = np.maximum(W.sum(axis=0), 1)
    Cz = np.where(vis[..., None], Cn, 0.0)
    cbar = Cz.sum(axis=0) / wsum[:, None]
    tbar = (W.T @ tcps) / wsum[:, None]
    r = (Cz - cbar) @ R.T + (tcps[:, None, :] - tbar[None])
    return np.where(vis, np.linalg.norm(r, axis=2), 0.0)


def _robust_mean_per_axis(x, prior_sigma):
    """Danish IRLS mean per axis; the scale never drops below 3× the prior σ (few samples)."""
    x = np.asarray(x, dtype=float)
    mean = np.empty(x.shape[1])
    w = np.empty_like(x)
    for a in range(x.shape[1]):
        col = x[:, a]
        m = float(np.median(col))
        for _ in range(50):
            scale = robust_scale(col - m, floor=3 * prior_sigma)
            wa = danish_weights((col - m) / scale, 1.5)
            m_new = float((wa * col).sum() / wa.sum())
            if abs(m_new - m) < 1e-12:
                break
            m = m_new
        mean[a], w[:, a] = m, wa
    return mean, w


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
        return solve_lsq(stations, touches, noise=noise)
    raise InvalidInputError(
        f"unknown solve method {method!r}", hint="use 'lsq' (default) or 'paper'", field="method"
    )


__all__ = [
    "Diagnostic",
    "NoiseModel",
    "SolveResult",
    "StationObservation",
    "TouchObservation",
    "TouchResidual",
    "procrustes_rotation",
    "solve",
    "solve_lsq",
    "solve_paper",
    "skew",
]
