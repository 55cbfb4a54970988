"""Simulated gantry rig: virtual gantry + structured-light camera + board, ground truth known.

Frames and units (docs/conventions.md): millimetres; base = gantry axes, origin at TCP zero;
tool = base axes translated to the TCP; ``X_tool = cam2tool · X_cam``, ``X_base = X_tool + tcp``,
so a point fixed in base is seen at ``X_cam = Rᵀ (X_base − tcp − T)``. Camera: pinhole, z along
the optical axis, x right (u), y down (v); pixel centres at integer (u, v) as in OpenCV.

Two kinds of base coordinates exist once the gantry is imperfect:

- the *true* (Cartesian) base frame, in which ``cam2tool``, ``board2base`` and the truth are
  expressed: origin at TCP zero, x along the actual X axis, the actual Y axis in the xy plane;
- the *commanded* (controller) coordinates the robot reports. The gantry axis model maps them to
  the actual TCP: ``tcp_actual = A · tcp_commanded + repeatability noise``, where the axis matrix
  ``A`` has as columns the actual displacement of a unit commanded move along X, Y, Z
  (``squareness_deg`` turns the Y column toward +X; ``axis_scale_ppm`` scales the columns).

A touch drives the TCP onto a circle centre ``p`` (true base) and reads the controller, so it
reports ``A⁻¹ · p`` plus the operator's touch noise (which also absorbs the repeatability of that
one positioning) plus any configured gross error. With ``A = I`` both kinds coincide.

Rendering is analytic per pixel: the ray through the (distorted) pixel centre meets the board
plane (a finite rectangle) or the background plane behind it; the cloud holds the intersection
(plus noise along the ray), the image the printed pattern integrated over the pixel square (exact
area coverage of a locally straight edge, the edge itself exact in board coordinates), then
optical blur and sensor noise. No rendering shortcut moves a circle: the image of a circle centre
is the projection of the 3D centre (the blob centroid differs from it by the small perspective
ellipse offset, which is physics).

Realism (``RigConfig.realism``, ``gantrycal simulate --realism ideal|real``)
--------------------------------------------------------------------------
``rig_config("ideal", noise=k)`` is the clean rig above (unit tests use it). ``rig_config("real",
seed=s, noise=k, **overrides)`` draws a rig harder than a real one from ``s``: vignetting
(``vignetting``, 25–35 % darker corners) times a left-right illumination gradient
(``illumination_gradient``, 5–8 %), barrel distortion ``k1``/``k2`` in the rendering camera only
(the detector and the solver are not told), blur 0.7–1 px, depth noise growing as z²
(``depth_noise_growth="quadratic"``) plus a smooth depth error fixed to the sensor's pixels
(``depth_field_mm``), holes on the dark print (``dark_hole_fraction``) and a few elsewhere, a
specular spot per capture (``specular_gray``: brighter, saturating image; no depth in its core),
the board tilted 2–10° (``max_tilt_deg`` for the verification poses), robot σ 0.005 mm and touch
σ 0.03 mm (unlike the solver's default prior), and edge pixels rendered by ``supersample``×
``supersample`` point samples traced through the lens instead of the exact coverage formula.
Every figure is in ``truth["config"]`` (ground_truth.json); the session ``meta`` holds only
``source`` and ``seed``: a real session does not know its own noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np

from .board import CORNER_NAMES, Board
from .errors import InvalidInputError
from .plan import PAPER_STATIONS, paper_plan
from .session import Session, Station, check_point3
from .transforms import (
    check_transform,
    invert_transform,
    rotation_from_euler,
    rotation_from_rotvec,
    transform_from,
)
from .verify import VERIFICATION_STATIONS

PAPER_GRAY = 200.0  # printed paper under the projector's white light
INK_GRAY = 40.0  # printed circles
TABLE_GRAY = 90.0  # the table (background plane) around the board
DEFAULT_WORKING_DISTANCE_MM = 470.0  # "~450 mm class": keeps the +40 mm Y station fully in view
DEFAULT_P0_TCP = (300.0, 200.0, 100.0)
DEFAULT_MAX_RANGE_MM = 1500.0

_CAPTURE_NAMES = PAPER_STATIONS
#: the simulator's verification stations V1..V4 around the TCP centring the moved board (base, mm)
VERIFICATION_OFFSETS_MM = ((-25.0, -15.0, 0.0), (25.0, -15.0, 0.0), (20.0, 15.0, 0.0),
                           (-10.0, 10.0, 60.0))
#: where the simulated wizard puts an extra calibration station (S3, ...): from P0, base mm
EXTRA_STATION_OFFSET_MM = (20.0, 20.0, 30.0)


def verification_station_tcps(centred_tcp) -> dict[str, np.ndarray]:
    """The simulator's verification stations: name → commanded TCP (base, mm) around
    ``centred_tcp`` (the TCP centring the moved board in view)."""
    c = check_point3(centred_tcp, name="centred tcp")
    return {name: c + np.array(d) for name, d in
            zip(VERIFICATION_STATIONS, VERIFICATION_OFFSETS_MM, strict=True)}


def calibration_station_offsets_mm() -> dict[str, list[float]]:
    """Where the simulator puts the calibration stations, from P0 (base, mm): the paper's
    stations (calib_core.plan.paper_plan) and ``extra`` for S3, ..."""
    plan = paper_plan(np.zeros(3))
    return {**{n: t.tolist() for n, t in zip(plan.names, plan.tcps, strict=True)},
            "extra": list(EXTRA_STATION_OFFSET_MM)}


def _default_cam2tool() -> np.ndarray:
    # camera looking down (cam z ≈ −base Z, cam x ≈ base X, cam y ≈ −base Y) with a few odd
    # degrees of mounting error about every axis, mounted off the TCP
    R = rotation_from_euler([2.7, -1.9, 181.4], "ZYX_intrinsic")
    return transform_from(R, [35.4, -59.7, 121.3])


def _board_centre_mm(board: Board) -> np.ndarray:
    """Centre of the circles' bounding box in the board frame (mm)."""
    p = board.points_mm()
    return 0.5 * (p.min(axis=0) + p.max(axis=0))


def centred_board2base(
    board: Board, cam2tool: np.ndarray, cam_origin_base, tilt_deg=(1.1, -0.7)
) -> np.ndarray:
    """Default board pose (4, 4): on the table, centred on the optical axis of a camera.

    The board's long axis (board y, along the rows) ≈ base X, turned 4.1° about the vertical,
    tilted by the rotation vector ``(tilt_deg[0], tilt_deg[1], 0)`` in degrees about base X and
    Y (default ≈ 1.3°), its centre ``DEFAULT_WORKING_DISTANCE_MM`` along the optical axis of the
    camera whose origin is at ``cam_origin_base`` (true base mm) with rotation ``cam2tool``.
    """
    tilt = rotation_from_rotvec(np.radians([float(tilt_deg[0]), float(tilt_deg[1]), 0.0]))
    R = tilt @ rotation_from_euler([-90.0 + 4.1, 0.0, 0.0], "ZYX_intrinsic")
    centre_base = np.asarray(cam_origin_base, dtype=float) + (
        DEFAULT_WORKING_DISTANCE_MM * np.asarray(cam2tool, dtype=float)[:3, 2]
    )
    return transform_from(R, centre_base - R @ _board_centre_mm(board))


def _finite_number(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise InvalidInputError(message_code="err_sim_number",
                                params={"name": name, "value": repr(v)}, field=name)
    if not np.isfinite(v):
        raise InvalidInputError(message_code="err_sim_finite",
                                params={"name": name, "value": repr(v)}, field=name)
    return float(v)


def _in_range(v: Any, name: str, lo: float, hi: float, unit: str = "") -> float:
    x = _finite_number(v, name)
    if not lo <= x <= hi:
        raise InvalidInputError(
            message_code="err_sim_range",
            params={"name": name, "lo": f"{lo:g}", "hi": f"{hi:g}", "unit": unit,
                    "value": f"{x:g}"},
            field=name, value=x,
        )
    return x


@dataclass(eq=False)
class RigConfig:
    """Simulated rig parameters. Lengths in mm, angles in degrees (validated on construction).

    ``cam2tool`` and ``board2base`` are (4, 4) rigid transforms in the true base frame;
    ``p0_tcp`` (3,) is the commanded start TCP. ``board2base=None`` (default) puts the board on
    the table centred in view of the camera at ``p0_tcp`` (:func:`centred_board2base`), for
    whatever board, camera mount and axis errors the config has; ``to_dict`` stores the result.
    Noise figures are 1σ. See the module docstring for the gantry axis model and touches.

    Raises
    ------
    InvalidInputError
        Naming the field, for any value out of its range (negative noise, width 0, ...).
    """

    width: int = 728
    height: int = 544
    fx: float = 1400.0
    fy: float = 1400.0
    cx: float | None = None  # None → (width − 1) / 2 (pixel centres at integers)
    cy: float | None = None
    k1: float = 0.0  # radial distortion, normalised coordinates: x_d = x (1 + k1 r² + k2 r⁴)
    k2: float = 0.0
    board: Board = field(
        default_factory=lambda: Board(cols=4, rows=11, spacing_mm=12.0, diameter_mm=9.0)
    )
    cam2tool: np.ndarray = field(default_factory=_default_cam2tool)
    board2base: np.ndarray | None = None  # None → centred_board2base() at p0_tcp
    p0_tcp: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_P0_TCP))
    depth_noise_mm: float = 0.005  # along the ray
    xy_noise_mm: float = 0.0  # camera x and y, independent
    hole_fraction: float = 0.0  # fraction of the board's pixels lost in blob-shaped holes
    image_noise: float = 2.0  # gray levels
    blur_px: float = 0.6  # Gaussian optical blur σ
    background_z_mm: float = 40.0  # table plane this far behind the board face
    robot_repeatability_mm: float = 0.01  # per axis
    touch_noise_mm: float = 0.02  # per axis, in reported (commanded) coordinates
    gross_touch_errors: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    squareness_deg: float = 0.0  # Y axis turned toward +X in the XY plane
    sensor_scale_ppm: float = 0.0  # cloud (1 + s·1e-6) too large about the camera origin
    axis_scale_ppm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_range_mm: float = DEFAULT_MAX_RANGE_MM  # farther intersections are invalid (NaN)
    # ---- realism (all off by default = "ideal"; see rig_config() and the module docstring)
    realism: Literal["ideal", "real"] = "ideal"  # a label recorded with the truth
    vignetting: float = 0.0  # relative darkening at the image corners (0.25 = 25 %)
    illumination_gradient: float = 0.0  # right edge brighter than the left by this fraction
    supersample: int = 1  # 1: exact area coverage; n ≥ 2: n×n point samples per edge pixel
    depth_noise_growth: Literal["constant", "quadratic"] = "constant"  # σ ∝ (z / 470 mm)²
    depth_field_mm: float = 0.0  # RMS of a smooth depth error field, fixed to the sensor
    depth_field_px: float = 80.0  # its correlation length (px)
    dark_hole_fraction: float = 0.0  # fraction of the dark print's pixels lost in the cloud
    specular_gray: float = 0.0  # peak of a Gaussian specular spot (grey levels) per capture
    specular_sigma_px: float = 30.0
    max_tilt_deg: float = 2.0  # verification board poses are re-tilted 0.2…this

    def __post_init__(self) -> None:
        for name, hi in (("width", 8192), ("height", 8192)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or not 16 <= v <= hi:
                raise InvalidInputError(
                    message_code="err_sim_pixels",
                    params={"name": name, "hi": str(hi), "value": repr(v)}, field=name,
                )
            setattr(self, name, int(v))
        for name in ("fx", "fy"):
            setattr(self, name, _in_range(getattr(self, name), name, 1.0, 1e6, " px"))
        for name, size in (("cx", self.width), ("cy", self.height)):
            v = getattr(self, name)
            if v is not None:
                setattr(self, name, _in_range(v, name, -size, 2 * size, " px"))
        for name in ("k1", "k2"):
            setattr(self, name, _in_range(getattr(self, name), name, -10.0, 10.0))
        if not isinstance(self.board, Board):
            raise InvalidInputError(
                message_code="err_sim_board", params={"got": type(self.board).__name__},
                field="board",
            )
        self.cam2tool = check_transform(self.cam2tool, name="cam2tool")
        self.p0_tcp = check_point3(self.p0_tcp, name="p0_tcp")
        for name, hi in (
            ("depth_noise_mm", 10.0),
            ("xy_noise_mm", 10.0),
            ("image_noise", 100.0),
            ("blur_px", 20.0),
            ("robot_repeatability_mm", 10.0),
            ("touch_noise_mm", 10.0),
        ):
            setattr(self, name, _in_range(getattr(self, name), name, 0.0, hi))
        self.hole_fraction = _in_range(self.hole_fraction, "hole_fraction", 0.0, 0.9)
        if self.realism not in ("ideal", "real"):
            raise InvalidInputError(
                message_code="err_unknown_choice",
                params={"name": "realism", "value": repr(self.realism)},
                hint_code="hint_use_one_of", hint_params={"choices": "'ideal', 'real'"},
                field="realism",
            )
        if self.depth_noise_growth not in ("constant", "quadratic"):
            raise InvalidInputError(
                message_code="err_unknown_choice",
                params={"name": "depth_noise_growth", "value": repr(self.depth_noise_growth)},
                hint_code="hint_use_one_of", hint_params={"choices": "'constant', 'quadratic'"},
                field="depth_noise_growth",
            )
        v = self.supersample
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or not 1 <= v <= 16:
            raise InvalidInputError(
                message_code="err_sim_integer",
                params={"name": "supersample", "lo": "1", "hi": "16", "value": repr(v)},
                field="supersample",
            )
        self.supersample = int(v)
        for name, lo, hi in (
            ("vignetting", 0.0, 0.9),
            ("illumination_gradient", -0.9, 0.9),
            ("depth_field_mm", 0.0, 10.0),
            ("depth_field_px", 2.0, 1e4),
            ("dark_hole_fraction", 0.0, 0.9),
            ("specular_gray", 0.0, 255.0),
            ("specular_sigma_px", 1.0, 1e4),
            ("max_tilt_deg", 0.2, 45.0),
        ):
            setattr(self, name, _in_range(getattr(self, name), name, lo, hi))
        self.background_z_mm = _in_range(self.background_z_mm, "background_z_mm", 0.01, 1e4, " mm")
        self.max_range_mm = _in_range(self.max_range_mm, "max_range_mm", 1.0, 1e6, " mm")
        self.squareness_deg = _in_range(self.squareness_deg, "squareness_deg", -10.0, 10.0, "°")
        self.sensor_scale_ppm = _in_range(
            self.sensor_scale_ppm, "sensor_scale_ppm", -1e5, 1e5, " ppm"
        )
        scales = tuple(self.axis_scale_ppm) if np.ndim(self.axis_scale_ppm) == 1 else ()
        if len(scales) != 3:
            raise InvalidInputError(
                message_code="err_sim_axis_scale", params={"value": repr(self.axis_scale_ppm)},
                field="axis_scale_ppm",
            )
        self.axis_scale_ppm = tuple(
            _in_range(s, f"axis_scale_ppm[{i}]", -1e5, 1e5, " ppm") for i, s in enumerate(scales)
        )
        if not isinstance(self.gross_touch_errors, dict):
            raise InvalidInputError(message_code="err_sim_gross_map", field="gross_touch_errors")
        gross = {}
        for key, vec in self.gross_touch_errors.items():
            corner = str(key).upper()
            if corner not in CORNER_NAMES:
                raise InvalidInputError(
                    message_code="err_sim_gross_corner", params={"corner": repr(key)},
                    hint_code="hint_corners",
                    field="gross_touch_errors",
                    corner=key,
                )
            gross[corner] = tuple(
                float(x) for x in check_point3(vec, name=f"gross_touch_errors[{corner}]")
            )
        self.gross_touch_errors = gross
        if self.board2base is None:
            # after the axis checks: the camera origin at P0 uses the actual (A·P0) position
            cam_origin = self.axis_matrix() @ self.p0_tcp + self.cam2tool[:3, 3]
            self.board2base = centred_board2base(self.board, self.cam2tool, cam_origin)
        self.board2base = check_transform(self.board2base, name="board2base")

    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) in px, the image centre when not given."""
        cx = (self.width - 1) / 2.0 if self.cx is None else self.cx
        cy = (self.height - 1) / 2.0 if self.cy is None else self.cy
        return cx, cy

    def axis_matrix(self) -> np.ndarray:
        """Gantry axis matrix A (3, 3): ``tcp_actual = A · tcp_commanded`` (columns = axes)."""
        th = np.radians(self.squareness_deg)
        s = 1.0 + np.asarray(self.axis_scale_ppm, dtype=float) * 1e-6
        return np.array(
            [[s[0], s[1] * np.sin(th), 0.0], [0.0, s[1] * np.cos(th), 0.0], [0.0, 0.0, s[2]]]
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (lists and numbers); :meth:`from_dict` inverts it."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "k1": self.k1,
            "k2": self.k2,
            "board": self.board.to_dict(),
            "cam2tool": self.cam2tool.tolist(),
            "board2base": self.board2base.tolist(),
            "p0_tcp": self.p0_tcp.tolist(),
            "depth_noise_mm": self.depth_noise_mm,
            "xy_noise_mm": self.xy_noise_mm,
            "hole_fraction": self.hole_fraction,
            "image_noise": self.image_noise,
            "blur_px": self.blur_px,
            "background_z_mm": self.background_z_mm,
            "robot_repeatability_mm": self.robot_repeatability_mm,
            "touch_noise_mm": self.touch_noise_mm,
            "gross_touch_errors": {k: list(v) for k, v in self.gross_touch_errors.items()},
            "squareness_deg": self.squareness_deg,
            "sensor_scale_ppm": self.sensor_scale_ppm,
            "axis_scale_ppm": list(self.axis_scale_ppm),
            "max_range_mm": self.max_range_mm,
            "realism": self.realism,
            "vignetting": self.vignetting,
            "illumination_gradient": self.illumination_gradient,
            "supersample": self.supersample,
            "depth_noise_growth": self.depth_noise_growth,
            "depth_field_mm": self.depth_field_mm,
            "depth_field_px": self.depth_field_px,
            "dark_hole_fraction": self.dark_hole_fraction,
            "specular_gray": self.specular_gray,
            "specular_sigma_px": self.specular_sigma_px,
            "max_tilt_deg": self.max_tilt_deg,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RigConfig:
        """Build from :meth:`to_dict` output; missing fields take their defaults.

        Raises
        ------
        InvalidInputError
            For unknown fields or invalid values.
        """
        if not isinstance(d, dict):
            raise InvalidInputError(message_code="err_sim_config_mapping",
                                    params={"got": type(d).__name__})
        allowed = set(cls.__dataclass_fields__)
        unknown = set(d) - allowed
        if unknown:
            raise InvalidInputError(
                message_code="err_sim_unknown_fields", params={"fields": sorted(unknown)},
                hint_code="hint_sim_allowed_fields", hint_params={"allowed": sorted(allowed)},
                fields=sorted(unknown),
            )
        kw = dict(d)
        if "board" in kw and isinstance(kw["board"], dict):
            kw["board"] = Board.from_dict(kw["board"])
        if "axis_scale_ppm" in kw and np.ndim(kw["axis_scale_ppm"]) == 1:
            kw["axis_scale_ppm"] = tuple(kw["axis_scale_ppm"])
        if "gross_touch_errors" in kw and isinstance(kw["gross_touch_errors"], dict):
            kw["gross_touch_errors"] = {k: tuple(v) for k, v in kw["gross_touch_errors"].items()}
        return cls(**kw)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RigConfig) and self.to_dict() == other.to_dict()


@dataclass(frozen=True, eq=False)
class Capture:
    """One simulated capture.

    image (H, W) uint8; cloud (H, W, 3) float32 camera-frame mm, NaN = invalid;
    tcp_reported (3,) commanded base mm (what the robot says); tcp_actual (3,) true base mm;
    true_centres_cam (N, 3) camera-frame centres, sensor scale applied (the lift oracle);
    visible (N,) bool, whole circle inside the image; true_centres_px (N, 2) [u, v] projections
    of the 3D centres (distortion applied).
    """

    image: np.ndarray
    cloud: np.ndarray
    tcp_reported: np.ndarray
    tcp_actual: np.ndarray
    true_centres_cam: np.ndarray
    visible: np.ndarray
    true_centres_px: np.ndarray


def _coverage(s_px: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Fraction of each pixel square on the negative side of a locally straight edge.

    ``s_px`` is the signed distance (px, positive outside) of the pixel centre to the edge and
    (gx, gy) the edge normal in pixel axes (any length). Exact for a straight edge: the square's
    projection on the normal is the sum of two uniforms, whose CDF is piecewise quadratic.
    """
    norm = np.hypot(gx, gy)
    a = np.abs(gx) / norm
    b = np.abs(gy) / norm
    a, b = np.maximum(a, b), np.maximum(np.minimum(a, b), 1e-3)
    p = 0.5 * (a + b)
    q = 0.5 * (a - b)
    t = -s_px

    def r2(x):
        x = np.maximum(x, 0.0)
        return x * x

    cdf = (r2(t + p) - r2(t + q) - r2(t - q) + r2(t - p)) / (2.0 * a * b)
    return np.clip(cdf, 0.0, 1.0)


def _undistort(xd, yd, k1: float, k2: float, *, check: bool = False):
    """Undistorted normalised coordinates of distorted ones (``x_d = x (1 + k1 r² + k2 r⁴)``).

    Newton on ``r_d = r (1 + k1 r² + k2 r⁴)`` per point; ``check`` raises when it folds over.
    """
    rd = np.hypot(xd, yd)
    r = rd.copy()
    for _ in range(30):
        r2 = r * r
        f = r * (1 + k1 * r2 + k2 * r2 * r2) - rd
        fp = 1 + 3 * k1 * r2 + 5 * k2 * r2 * r2
        if np.any(fp <= 0):
            break
        r = r - f / fp
    if check:
        r2 = r * r
        resid = np.abs(r * (1 + k1 * r2 + k2 * r2 * r2) - rd).max()
        fp = 1 + 3 * k1 * r2 + 5 * k2 * r2 * r2
        if resid > 1e-12 or np.any(fp <= 0):
            raise InvalidInputError(
                message_code="err_sim_distortion", params={"k1": f"{k1:g}", "k2": f"{k2:g}"},
                hint_code="hint_sim_distortion",
                field="k1",
            )
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(rd > 0, r / rd, 1.0)
    return xd * f, yd * f


def _smooth_field(rng: np.random.Generator, height: int, width: int, cell: float) -> np.ndarray:
    """Smooth random field (H, W) float32 of unit RMS, correlation length ≈ ``cell`` px."""
    c = max(2, int(round(cell)))
    coarse = rng.standard_normal((height // c + 4, width // c + 4)).astype(np.float32)
    big = cv2.resize(coarse, ((width // c + 4) * c, (height // c + 4) * c),
                     interpolation=cv2.INTER_CUBIC)
    f = big[2 * c : 2 * c + height, 2 * c : 2 * c + width]
    f = f - f.mean()
    return (f / max(float(np.sqrt(np.mean(f * f))), 1e-12)).astype(np.float32)


class SimRig:
    """A deterministic virtual gantry + camera + board (all randomness from ``seed``).

    Parameters
    ----------
    config : RigConfig
        Copied (and validated again) on construction.
    seed : int
        Seed of the ``np.random.Generator`` every random draw comes from, in call order.
    """

    def __init__(self, config: RigConfig, seed: int) -> None:
        if not isinstance(config, RigConfig):
            raise InvalidInputError(message_code="err_sim_config_type",
                                    params={"got": type(config).__name__}, field="config")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise InvalidInputError(message_code="err_sim_seed", params={"value": repr(seed)},
                                    field="seed")
        self.config = RigConfig.from_dict(config.to_dict())
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.board = self.config.board
        self.axis_matrix = self.config.axis_matrix()
        self._axis_inv = np.linalg.inv(self.axis_matrix)
        self.cam2tool = self.config.cam2tool.copy()
        self.board2base = self.config.board2base.copy()
        self._centres_board = self.board.points_mm()
        self._centre_board = _board_centre_mm(self.board)
        ext_x, ext_y = self.board.extent_mm()
        # finite board: circles' bounding box plus the quiet zone (the printed outline)
        self._half_rect = 0.5 * np.array([ext_x, ext_y]) + self.board.quiet_zone_mm
        self._scale = 1.0 + self.config.sensor_scale_ppm * 1e-6
        self._rays()
        # working distance kept by tcp_centred(): that of the start TCP to the start board
        cam_base = self.axis_matrix @ self.config.p0_tcp + self.cam2tool[:3, 3]
        centre = self._board_centre_base()
        self.working_distance_mm = float(self.cam2tool[:3, 2] @ (centre - cam_base))
        self._illumination = self._illumination_map()
        # the sensor's own smooth depth error, fixed to its pixels (drawn from a generator of
        # its own so that switching it on does not change the other draws)
        self._depth_field = None
        if self.config.depth_field_mm > 0:
            frng = np.random.default_rng([self.seed, 0x5EED])
            cfg = self.config
            self._depth_field = cfg.depth_field_mm * _smooth_field(
                frng, cfg.height, cfg.width, cfg.depth_field_px
            )

    def _illumination_map(self) -> np.ndarray | None:
        """Relative brightness (H, W): vignetting × left-right gradient; None when flat.

        Vignetting ``1 − v (0.6 ρ² + 0.4 ρ⁴)`` with ρ = distance from the principal point over
        the distance of the farthest image corner (so the corners lose ``v``); the gradient is
        linear in u, ``1 + g (u − cx) / (W − 1)`` (right minus left = g).
        """
        cfg = self.config
        if cfg.vignetting == 0 and cfg.illumination_gradient == 0:
            return None
        cx, cy = cfg.principal_point
        u = np.arange(cfg.width, dtype=float) - cx
        v = np.arange(cfg.height, dtype=float) - cy
        uu, vv = np.meshgrid(u, v)
        r_corner = max(np.hypot(max(abs(u[0]), abs(u[-1])), max(abs(v[0]), abs(v[-1]))), 1.0)
        rho2 = (uu * uu + vv * vv) / r_corner**2
        vig = 1.0 - cfg.vignetting * (0.6 * rho2 + 0.4 * rho2 * rho2)
        grad = 1.0 + cfg.illumination_gradient * uu / (cfg.width - 1)
        return (vig * grad).astype(np.float32)

    # ----------------------------------------------------------------- camera model
    def _rays(self) -> None:
        cfg = self.config
        cx, cy = cfg.principal_point
        u = (np.arange(cfg.width, dtype=float) - cx) / cfg.fx
        v = (np.arange(cfg.height, dtype=float) - cy) / cfg.fy
        xd, yd = np.meshgrid(u, v)
        if cfg.k1 or cfg.k2:
            xd, yd = _undistort(xd, yd, cfg.k1, cfg.k2, check=True)
        self._dx = xd  # ray direction (dx, dy, 1) in the camera frame, per pixel
        self._dy = yd
        self._inv_norm = 1.0 / np.sqrt(xd * xd + yd * yd + 1.0)

    def project(self, points_cam) -> np.ndarray:
        """Pixel [u, v] (N, 2) of camera-frame points (N, 3) mm, lens distortion applied.

        Points at or behind the camera plane give NaN.
        """
        p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        cfg = self.config
        cx, cy = cfg.principal_point
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.where(p[:, 2] > 0, p[:, 2], np.nan)
            x, y = p[:, 0] / z, p[:, 1] / z
        r2 = x * x + y * y
        f = 1 + cfg.k1 * r2 + cfg.k2 * r2 * r2
        return np.stack([cfg.fx * x * f + cx, cfg.fy * y * f + cy], axis=1)

    # ----------------------------------------------------------------- gantry and board
    def _board_centre_base(self) -> np.ndarray:
        return self.board2base[:3, :3] @ self._centre_board + self.board2base[:3, 3]

    def actual_tcp(self, tcp_commanded) -> np.ndarray:
        """Noise-free actual TCP (true base mm) of a commanded TCP: ``A · commanded``."""
        return self.axis_matrix @ check_point3(tcp_commanded, name="tcp_commanded")

    def tcp_centred(self, distance_mm: float | None = None) -> np.ndarray:
        """Commanded TCP (3,) at which the current board's centre is on the optical axis.

        ``distance_mm`` along the optical axis; default: the working distance of the start TCP
        to the start board (``working_distance_mm``, 470 mm for the default config).
        """
        d = self.working_distance_mm if distance_mm is None else float(distance_mm)
        cam_base = self._board_centre_base() - d * self.cam2tool[:3, 2]
        return self._axis_inv @ (cam_base - self.cam2tool[:3, 3])

    def move_board(self, board2base: np.ndarray) -> None:
        """Put the board at a new pose (verification). (4, 4) board → true base."""
        self.board2base = check_transform(board2base, name="board2base")

    def random_board_pose(self) -> np.ndarray:
        """A plausible new board pose near the current one (4, 4), still on the table.

        Turned 3–12° about the vertical (staying within ±15° of the start pose's heading),
        re-tilted 0.2…``max_tilt_deg`` (default 2°), moved 20–60 mm in X and Y and ±5 mm in
        Z; the whole board is in view from :meth:`tcp_centred` after :meth:`move_board`.
        """
        rng = self.rng

        def yaw_deg(R):
            return np.degrees(np.arctan2(R[1, 0], R[0, 0]))

        yaw = yaw_deg(self.board2base[:3, :3])
        step = rng.choice([-1.0, 1.0]) * rng.uniform(3.0, 12.0)
        # repeated moves must not turn the long axis away from the image's long side
        yaw0 = yaw_deg(self.config.board2base[:3, :3])
        if abs((yaw + step - yaw0 + 180.0) % 360.0 - 180.0) > 15.0:
            step = -step
        yaw += step
        tilt_axis = rng.uniform(0, 2 * np.pi)
        tilt = np.radians(rng.uniform(0.2, self.config.max_tilt_deg)) * np.array(
            [np.cos(tilt_axis), np.sin(tilt_axis), 0.0]
        )
        R_new = rotation_from_rotvec(tilt) @ rotation_from_euler([yaw, 0, 0], "ZYX_intrinsic")
        shift = rng.choice([-1.0, 1.0], size=2) * rng.uniform(20.0, 60.0, size=2)
        centre = self._board_centre_base() + np.array([shift[0], shift[1], rng.uniform(-5, 5)])
        return transform_from(R_new, centre - R_new @ self._centre_board)

    def true_centres_base(self) -> np.ndarray:
        """All circle centres of the current board in the true base frame, (N, 3) mm."""
        return self._centres_board @ self.board2base[:3, :3].T + self.board2base[:3, 3]

    def true_corner_base(self, corner: str) -> np.ndarray:
        """True base-frame centre (3,) mm of corner circle A–D of the current board."""
        return self.true_centres_base()[self.board.corner_index(corner)]

    def touch(self, corner: str | None = None, circle: tuple[int, int] | None = None) -> np.ndarray:
        """Reported (commanded) base coordinates (3,) mm of a TCP touch on a circle centre.

        ``A⁻¹ · true centre`` + N(0, touch_noise) per axis + the configured gross error of that
        corner (if the circle is a corner listed in ``gross_touch_errors``).

        Raises
        ------
        InvalidInputError
            Unless exactly one of ``corner`` / ``circle`` names a circle of the board.
        """
        if (corner is None) == (circle is None):
            raise InvalidInputError(message_code="err_sim_touch_target")
        if corner is not None:
            index = self.board.corner_index(corner)
        else:
            if len(circle) != 2:
                raise InvalidInputError(message_code="err_sim_touch_circle",
                                        params={"value": repr(circle)})
            index = self.board.index(int(circle[0]), int(circle[1]))
        true = self.true_centres_base()[index]
        reported = self._axis_inv @ true + self.rng.normal(0.0, 1.0, 3) * self.config.touch_noise_mm
        name = self.board.corner_name(index)
        if name in self.config.gross_touch_errors:
            reported = reported + np.asarray(self.config.gross_touch_errors[name])
        return reported

    # ----------------------------------------------------------------- capture
    def capture(self, tcp_commanded) -> Capture:
        """Move to a commanded TCP (base mm) and take one image + organized cloud."""
        cmd = check_point3(tcp_commanded, name="tcp_commanded")
        rep = self.config.robot_repeatability_mm
        actual = self.axis_matrix @ cmd + self.rng.normal(0.0, 1.0, 3) * rep
        cam2base = self.cam2tool.copy()
        cam2base[:3, 3] += actual
        board2cam = invert_transform(cam2base) @ self.board2base
        centres_cam = self._centres_board @ board2cam[:3, :3].T + board2cam[:3, 3]
        image, cloud = self._render(board2cam)
        px = self.project(centres_cam)
        return Capture(
            image=image,
            cloud=cloud,
            tcp_reported=cmd,
            tcp_actual=actual,
            true_centres_cam=centres_cam * self._scale,
            visible=self._visible(board2cam, centres_cam),
            true_centres_px=px,
        )

    def _visible(self, board2cam: np.ndarray, centres_cam: np.ndarray) -> np.ndarray:
        # a circle is visible when its whole rim projects inside the image, in front of the camera
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        r = 0.5 * self.board.diameter_mm
        rim = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(ang)], axis=1)
        rim_cam = rim @ board2cam[:3, :3].T  # (K, 3) offsets in the camera frame
        pts = centres_cam[:, None, :] + rim_cam[None, :, :]
        uv = self.project(pts.reshape(-1, 3)).reshape(len(centres_cam), -1, 2)
        cfg = self.config
        inside = (
            (uv[..., 0] >= 0)
            & (uv[..., 0] <= cfg.width - 1)
            & (uv[..., 1] >= 0)
            & (uv[..., 1] <= cfg.height - 1)
        )
        # the printed face must face the camera (n·o < 0 with n the board normal in cam)
        facing = board2cam[:3, 2] @ board2cam[:3, 3] < 0
        return inside.all(axis=1) & facing

    def preview_image(self, tcp_commanded, seed: int = 0) -> np.ndarray:
        """The image the camera would take at a commanded TCP (base mm), for a live preview:
        no repeatability noise, and image noise from its own generator (``seed``), so the rig's
        random stream — and with it every later capture — is untouched. uint8 (H, W)."""
        cmd = check_point3(tcp_commanded, name="tcp_commanded")
        cam2base = self.cam2tool.copy()
        cam2base[:3, 3] += self.axis_matrix @ cmd
        board2cam = invert_transform(cam2base) @ self.board2base
        image, _ = self._render(board2cam, np.random.default_rng(seed))
        return image

    def _render(self, board2cam: np.ndarray,
                rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        rng = self.rng if rng is None else rng
        dx, dy = self._dx, self._dy
        o = board2cam[:3, 3]
        ex, ey, n = board2cam[:3, 0], board2cam[:3, 1], board2cam[:3, 2]
        h = float(n @ o)  # board plane: n·X = h; < 0 when the printed face looks at the camera
        denom = n[0] * dx + n[1] * dy + n[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_board = h / denom  # X = t·(dx, dy, 1)
            t_bg = (h - cfg.background_z_mm) / denom
        facing = h < 0
        # board-plane coordinates relative to the rectangle centre, mm
        c = self._centre_board
        bx = (ex[0] * dx + ex[1] * dy + ex[2]) * t_board - (ex @ o + c[0])
        by = (ey[0] * dx + ey[1] * dy + ey[2]) * t_board - (ey @ o + c[1])
        hx, hy = self._half_rect
        qx = np.abs(bx) - hx
        qy = np.abs(by) - hy
        front = (t_board > 0) & facing
        on_board = front & (qx <= 0) & (qy <= 0)

        # ---------------- cloud
        t = np.where(on_board, t_board, t_bg)
        valid = (t > 0) & (t <= cfg.max_range_mm * self._inv_norm)
        if cfg.depth_noise_mm > 0:
            sigma = cfg.depth_noise_mm * self._inv_norm  # along the ray, in units of t
            if cfg.depth_noise_growth == "quadratic":  # triangulation: σz ∝ z²
                sigma = sigma * np.square(np.where(valid, t, 0.0) / DEFAULT_WORKING_DISTANCE_MM)
            t = t + rng.standard_normal(t.shape) * sigma
        if self._depth_field is not None:
            t = t + self._depth_field * self._inv_norm
        cloud = np.empty((cfg.height, cfg.width, 3), dtype=np.float32)
        s = self._scale
        cloud[..., 0] = t * dx * s
        cloud[..., 1] = t * dy * s
        cloud[..., 2] = t * s
        if cfg.xy_noise_mm > 0:
            cloud[..., :2] += rng.standard_normal(
                (cfg.height, cfg.width, 2), dtype=np.float32
            ) * np.float32(cfg.xy_noise_mm * s)
        invalid = ~valid
        if cfg.hole_fraction > 0:
            invalid |= self._holes(on_board, rng=rng)

        # ---------------- image
        image = self._shade(bx, by, qx, qy, front, board2cam)
        if cfg.dark_hole_fraction > 0:
            # structured light loses dark (and glossy) print: the holes cling to the dark areas
            # (the circles of a dark-on-light board, the board around light circles)
            dark = on_board & (np.abs(image - INK_GRAY) < 0.5 * (PAPER_GRAY - INK_GRAY))
            invalid |= self._holes(dark, cfg.dark_hole_fraction, cell=4, rng=rng)
        if self._illumination is not None:
            image = image * self._illumination
        if cfg.specular_gray > 0 and on_board.any():
            # a specular highlight somewhere on the board: brightens the image (it may
            # saturate) and blinds the depth sensor in its core
            vs, us = np.nonzero(on_board)
            k = int(rng.integers(len(us)))
            cx, cy = float(us[k]), float(vs[k])
            uu = np.arange(cfg.width, dtype=np.float32) - cx
            vv = np.arange(cfg.height, dtype=np.float32) - cy
            s2 = np.float32(2.0 * cfg.specular_sigma_px**2)
            spot = np.exp(-(vv[:, None] ** 2 + uu[None, :] ** 2) / s2)
            image = image + np.float32(cfg.specular_gray) * spot
            invalid |= on_board & (spot > 0.5)
        cloud[invalid] = np.nan
        if cfg.blur_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), sigmaX=cfg.blur_px, sigmaY=cfg.blur_px)
        if cfg.image_noise > 0:
            image += rng.standard_normal(image.shape, dtype=np.float32) * np.float32(
                cfg.image_noise
            )
        return np.clip(np.rint(image), 0, 255).astype(np.uint8), cloud

    def _holes(self, on_board: np.ndarray, fraction: float | None = None, cell: int = 24,
               rng: np.random.Generator | None = None):
        # blob-shaped holes: threshold a smooth random field at the quantile that removes the
        # requested fraction of the board's (or the masked) pixels
        cfg = self.config
        fraction = cfg.hole_fraction if fraction is None else fraction
        rng = self.rng if rng is None else rng
        coarse = rng.standard_normal((cfg.height // cell + 3, cfg.width // cell + 3)).astype(
            np.float32
        )
        field_ = cv2.resize(
            coarse, (cfg.width + 3 * cell, cfg.height + 3 * cell), interpolation=cv2.INTER_CUBIC
        )[cell : cell + cfg.height, cell : cell + cfg.width]
        vals = field_[on_board]
        if vals.size == 0:
            return np.zeros(on_board.shape, dtype=bool)
        thr = np.quantile(vals, 1.0 - fraction)
        return on_board & (field_ > thr)

    def _shade(self, bx, by, qx, qy, front, board2cam) -> np.ndarray:
        """Pixel-integrated printed pattern, float32 gray levels (H, W), before blur/noise.

        ``supersample`` = 1: exact area coverage of the locally straight edge; n ≥ 2: every
        pixel near an edge is the mean of n×n point samples, each traced through the lens
        (distortion included) to the board: a renderer that shares no assumption with the
        detector's coverage model.
        """
        cfg = self.config
        board = self.board
        if board.polarity == "dark_on_light":
            paper, ink = PAPER_GRAY, INK_GRAY
        else:
            paper, ink = INK_GRAY, PAPER_GRAY
        image = np.full((cfg.height, cfg.width), TABLE_GRAY, dtype=np.float32)
        if not front.any():
            return image
        # local Jacobian of board coordinates w.r.t. pixel coordinates (mm/px)
        bx_v, bx_u = np.gradient(bx)
        by_v, by_u = np.gradient(by)
        # crude upper bound of mm per pixel, to select pixels near an edge
        mm_per_px = np.sqrt(np.nanmax(np.where(front, bx_u**2 + bx_v**2 + by_u**2 + by_v**2, 0)))
        band = 1.5 * mm_per_px

        # board rectangle edge (board vs table)
        sd_rect = np.maximum(qx, qy)
        region = front & (sd_rect < band)
        cov_rect = (front & (sd_rect <= -band)).astype(float).ravel()
        idx = np.flatnonzero(region & (sd_rect > -band))
        if idx.size:
            fx, fy = bx.ravel()[idx], by.ravel()[idx]
            use_x = qx.ravel()[idx] > qy.ravel()[idx]
            nx = np.where(use_x, np.sign(fx), 0.0)
            ny = np.where(use_x, 0.0, np.sign(fy))
            gx = nx * bx_u.ravel()[idx] + ny * by_u.ravel()[idx]
            gy = nx * bx_v.ravel()[idx] + ny * by_v.ravel()[idx]
            g = np.hypot(gx, gy)
            cov_rect[idx] = _coverage(sd_rect.ravel()[idx] / g, gx, gy)
        cov_rect = cov_rect.reshape(bx.shape)

        # circles: nearest centre among the two rows bracketing the pixel (sufficient within
        # spacing − radius of any circle, which covers the edge band)
        idx = np.flatnonzero(region)
        c = self._centre_board
        s = board.spacing_mm
        radius = 0.5 * board.diameter_mm
        px = bx.ravel()[idx] + c[0]
        py = by.ravel()[idx] + c[1]
        r0 = np.clip(np.floor(py / s), 0, board.rows - 1)
        best_d2 = np.full(idx.size, np.inf)
        best_cx = np.zeros(idx.size)
        best_cy = np.zeros(idx.size)
        for r in (r0, np.clip(r0 + 1, 0, board.rows - 1)):
            par = r % 2
            col = np.clip(np.rint((px / s - par) / 2), 0, board.cols - 1)
            ccx = (2 * col + par) * s
            ccy = r * s
            d2 = (px - ccx) ** 2 + (py - ccy) ** 2
            better = d2 < best_d2
            best_d2 = np.where(better, d2, best_d2)
            best_cx = np.where(better, ccx, best_cx)
            best_cy = np.where(better, ccy, best_cy)
        dist = np.sqrt(best_d2)
        sd = dist - radius
        cov_circle = np.zeros(bx.size)
        near = np.abs(sd) < band
        inner = sd <= -band
        cov_circle[idx[inner]] = 1.0
        k = idx[near]
        if k.size:
            dd = np.maximum(dist[near], 1e-12)
            nx = (px[near] - best_cx[near]) / dd
            ny = (py[near] - best_cy[near]) / dd
            gx = nx * bx_u.ravel()[k] + ny * by_u.ravel()[k]
            gy = nx * bx_v.ravel()[k] + ny * by_v.ravel()[k]
            g = np.hypot(gx, gy)
            cov_circle[k] = _coverage(sd[near] / g, gx, gy)
        cov_circle = cov_circle.reshape(bx.shape)
        board_gray = paper + (ink - paper) * cov_circle
        image = (TABLE_GRAY + (board_gray - TABLE_GRAY) * cov_rect).astype(np.float32)
        if cfg.supersample > 1:
            rect_idx = np.flatnonzero(region & (sd_rect > -band))
            edge = np.union1d(rect_idx, k)
            if edge.size:
                image.ravel()[edge] = self._point_sampled(edge, board2cam, paper, ink)
        return image

    def _point_sampled(self, idx: np.ndarray, board2cam, paper: float, ink: float) -> np.ndarray:
        """Mean grey of n×n point samples in each pixel ``idx`` (flat indices), (len(idx),)."""
        cfg = self.config
        n = cfg.supersample
        cx, cy = cfg.principal_point
        off = (np.arange(n) + 0.5) / n - 0.5
        ou, ov = (a.ravel() for a in np.meshgrid(off, off))
        out = np.empty(idx.size, dtype=np.float64)
        o = board2cam[:3, 3]
        ex, ey, nrm = board2cam[:3, 0], board2cam[:3, 1], board2cam[:3, 2]
        h = float(nrm @ o)
        c = self._centre_board
        hx, hy = self._half_rect
        board = self.board
        s = board.spacing_mm
        radius = 0.5 * board.diameter_mm
        for start in range(0, idx.size, 8192):
            sel = idx[start : start + 8192]
            u = (sel % cfg.width)[:, None] + ou[None, :]
            v = (sel // cfg.width)[:, None] + ov[None, :]
            xd, yd = (u - cx) / cfg.fx, (v - cy) / cfg.fy
            if cfg.k1 or cfg.k2:
                xd, yd = _undistort(xd, yd, cfg.k1, cfg.k2)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = h / (nrm[0] * xd + nrm[1] * yd + nrm[2])
            px = (ex[0] * xd + ex[1] * yd + ex[2]) * t - ex @ o  # board frame mm
            py = (ey[0] * xd + ey[1] * yd + ey[2]) * t - ey @ o
            on = (t > 0) & (np.abs(px - c[0]) <= hx) & (np.abs(py - c[1]) <= hy)
            # nearest grid centre: rows r0, r0 + 1 around the sample, the nearest column each
            r0 = np.clip(np.floor(py / s), 0, board.rows - 1)
            in_circle = np.zeros(u.shape, dtype=bool)
            for r in (r0, np.clip(r0 + 1, 0, board.rows - 1)):
                par = r % 2
                col = np.clip(np.rint((px / s - par) / 2), 0, board.cols - 1)
                d2 = (px - (2 * col + par) * s) ** 2 + (py - r * s) ** 2
                in_circle |= d2 <= radius * radius
            gray = np.where(on, np.where(in_circle, ink, paper), TABLE_GRAY)
            out[start : start + sel.size] = gray.mean(axis=1)
        return out.astype(np.float32)


Realism = Literal["ideal", "real"]

#: What ``realism="real"`` draws, per seed (ranges; see :func:`rig_config`).
REAL_RANGES: dict[str, tuple[float, float]] = {
    "vignetting": (0.25, 0.35),
    "illumination_gradient": (0.05, 0.08),  # random sign: left or right brighter
    "k1": (-0.15, -0.05),  # barrel distortion the solver and the detector are not told about
    "k2": (-0.05, 0.05),
    "blur_px": (0.7, 1.0),
    "board_tilt_deg": (2.0, 10.0),
    "specular_gray": (35.0, 60.0),
    "specular_sigma_px": (15.0, 30.0),
}
#: Fixed figures of ``realism="real"`` (at ``noise=1``). The robot and touch σ differ from the
#: solver's default prior on purpose (``solve.NoiseModel``: robot 0.01, touch 0.02 mm).
REAL_FIXED: dict[str, Any] = {
    "depth_noise_mm": 0.006,  # at 470 mm, growing with z²
    "depth_noise_growth": "quadratic",
    "depth_field_mm": 0.004,
    "depth_field_px": 90.0,
    "image_noise": 2.5,
    "robot_repeatability_mm": 0.005,
    "touch_noise_mm": 0.03,
    "hole_fraction": 0.01,
    "dark_hole_fraction": 0.15,
    "supersample": 4,
    "max_tilt_deg": 10.0,
}


def rig_config(
    realism: Realism = "ideal", *, seed: int = 0, noise: float = 1.0, **overrides: Any
) -> RigConfig:
    """A :class:`RigConfig` of the given realism; ``overrides`` are RigConfig fields.

    ``ideal``: today's defaults (``RigConfig()``) with the noise figures (depth, image, robot,
    touch) times ``noise``. ``real``: a rig harder than a real one, drawn from ``seed`` (each
    seed its own rig, ranges :data:`REAL_RANGES`, fixed figures :data:`REAL_FIXED`): vignetting
    25–35 % at the corners, a 5–8 % left-right illumination gradient, barrel lens distortion
    only the renderer knows, blur 0.7–1 px, depth noise ∝ z² plus a smooth depth error field
    fixed to the sensor, holes clinging to the dark circles, a specular spot per capture, the
    board tilted 2–10° (verification poses too), robot σ 0.005 mm and touch σ 0.03 mm (×
    ``noise``), edge pixels point-sampled 4×4 through the lens. None of it reaches the session
    ``meta``: it is in the ground truth's ``config`` only.

    Raises
    ------
    InvalidInputError
        Unknown realism, or invalid overrides (as :class:`RigConfig`).
    """
    noise = _in_range(noise, "noise", 0.0, 100.0)
    if realism == "ideal":
        kw: dict[str, Any] = {
            "depth_noise_mm": 0.005 * noise,
            "image_noise": 2.0 * noise,
            "robot_repeatability_mm": 0.01 * noise,
            "touch_noise_mm": 0.02 * noise,
        }
        kw.update(overrides)
        return RigConfig(**kw)
    if realism != "real":
        raise InvalidInputError(
            message_code="err_unknown_choice", params={"name": "realism", "value": repr(realism)},
            hint_code="hint_use_one_of", hint_params={"choices": "'ideal', 'real'"},
            field="realism",
        )
    rng = np.random.default_rng([int(seed), 0x4EA1])
    draw = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in REAL_RANGES.items()}
    draw["illumination_gradient"] *= float(rng.choice([-1.0, 1.0]))
    tilt_dir = rng.uniform(0.0, 2.0 * np.pi)
    tilt = draw.pop("board_tilt_deg")
    kw = {**REAL_FIXED, **draw, "realism": "real"}
    for name in ("depth_noise_mm", "depth_field_mm", "image_noise", "robot_repeatability_mm",
                 "touch_noise_mm"):
        kw[name] = kw[name] * noise
    kw.update(overrides)
    cfg = RigConfig(**kw)
    if "board2base" not in overrides:
        cam_origin = cfg.axis_matrix() @ cfg.p0_tcp + cfg.cam2tool[:3, 3]
        tilt_deg = (tilt * np.cos(tilt_dir), tilt * np.sin(tilt_dir))
        kw["board2base"] = centred_board2base(cfg.board, cfg.cam2tool, cam_origin, tilt_deg)
        cfg = RigConfig(**kw)
    return cfg


def _station_truth(name: str, cap: Capture) -> dict[str, Any]:
    return {
        "name": name,
        "tcp_commanded": cap.tcp_reported.tolist(),
        "tcp_actual": cap.tcp_actual.tolist(),
        "true_centres_cam": cap.true_centres_cam.tolist(),
        "true_centres_px": cap.true_centres_px.tolist(),
        "visible": cap.visible.tolist(),
    }


MISTAKES = ("py_along_x", "metres_as_mm", "sign_flip", "corners_mirrored", "corners_rotated_180",
            "corners_columns_reversed", "touch_other_corner", "touch_neighbour",
            "stations_swapped", "stale_tcp", "copied_tcp", "inches_as_mm", "left_handed")
_NAME_MISTAKES = {
    "corners_mirrored": {"A": "C", "B": "D", "C": "A", "D": "B"},
    "corners_rotated_180": {"A": "D", "B": "C", "C": "B", "D": "A"},
    "corners_columns_reversed": {"A": "B", "B": "A", "C": "D", "D": "C"},
    "touch_other_corner": {"C": "D"},
}


def simulate_session(
    seed: int,
    *,
    config: RigConfig | None = None,
    station_tcps: list | None = None,
    verification: bool = True,
    verification_tcps: list | None = None,
    mistake: str | None = None,
) -> tuple[Session, dict[str, Any]]:
    """Simulate a whole paper-style session (§4.1) and return it with its ground truth.

    ``mistake`` simulates an operator's gross protocol mistake (recorded in ``truth["mistake"]``):
    ``py_along_x`` — PY was jogged along X but recorded as the Y move; ``metres_as_mm`` — every
    cloud is written in metres while the session says mm; ``sign_flip`` — PY's recorded TCP move
    has the wrong sign; and the rest of :data:`MISTAKES` (calib_core.consistency names each):
    ``corners_mirrored`` / ``corners_rotated_180`` / ``corners_columns_reversed`` — the corner
    names of another generator (A↔C B↔D / A↔D B↔C / A↔B C↔D); ``touch_other_corner`` — touch C
    taken on corner D; ``touch_neighbour`` — touch A taken on circle (1, 0); ``stations_swapped``
    — PX and PY TCPs swapped; ``stale_tcp`` — PY carries an old TCP 150 mm away; ``copied_tcp``
    — PY carries PX's TCP; ``inches_as_mm`` — clouds in inches; ``left_handed`` — clouds with x
    negated (a mirrored camera frame).

    Calibration: touches A–D, stations P0, PX, PY (+ S3, S4, ... for extra ``station_tcps``,
    commanded base mm; default the paper's P0, P0 + 40 mm X, P0 + 40 mm Y). Verification
    (``verification=True``): the board moved to :meth:`SimRig.random_board_pose`, A–D touched
    again, stations V1..V4 at ``verification_tcps`` (commanded; default around the moved board's
    centred TCP c: c + (−25, −15, 0), c + (25, −15, 0), c + (20, 15, 0), c + (−10, 10, 60)).

    Returns
    -------
    session : Session
    truth : dict
        JSON-friendly: ``seed``, ``config``, ``cam2tool``, ``axis_matrix``, ``board2base``,
        ``corners_base`` (true base), ``stations`` (list of per-station
        dicts: name, tcp_commanded, tcp_actual, true_centres_cam, true_centres_px, visible) and,
        with verification, ``verification_board2base``, ``verification_corners_base``,
        ``verification_tcp_centred``, ``verification_stations``.
    """
    config = RigConfig() if config is None else config
    rig = SimRig(config, seed)
    session = Session(board=rig.board, meta={"source": "simulated", "seed": int(seed)})
    truth: dict[str, Any] = {
        "seed": int(seed),
        "config": rig.config.to_dict(),
        "cam2tool": rig.cam2tool.tolist(),
        "axis_matrix": rig.axis_matrix.tolist(),
        "board2base": rig.board2base.tolist(),
        "corners_base": {k: rig.true_corner_base(k).tolist() for k in CORNER_NAMES},
    }

    def touch_all(touches: list, mistakes: bool = False) -> None:
        names = _NAME_MISTAKES.get(mistake, {}) if mistakes else {}
        for k in CORNER_NAMES:
            if mistakes and mistake == "touch_neighbour" and k == "A":
                base = rig.touch(circle=(1, 0))
            else:
                base = rig.touch(corner=names.get(k, k))
            touches.append(session.make_touch(base, corner=k))

    def station_name(i: int) -> str:
        return _CAPTURE_NAMES[i] if i < len(_CAPTURE_NAMES) else f"S{i}"

    if mistake is not None and mistake not in MISTAKES:
        raise InvalidInputError(message_code="err_unknown_choice",
                                params={"name": "mistake", "value": repr(mistake)},
                                hint_code="hint_use_one_of",
                                hint_params={"choices": ", ".join(MISTAKES)}, field="mistake")
    touch_all(session.touches, mistakes=True)
    if station_tcps is None:
        p0 = rig.config.p0_tcp
        station_tcps = paper_plan(p0).tcps
    truth["stations"] = []
    truth["mistake"] = mistake
    for i, tcp in enumerate(station_tcps):
        name = station_name(i)
        tcp = check_point3(tcp, name=f"station {name} tcp")
        jog = tcp
        if mistake == "py_along_x" and i == 2:  # jogged along X instead of Y
            jog = station_tcps[0] + np.array([np.linalg.norm(tcp - station_tcps[0]), 0.0, 0.0])
            jog = jog + np.array([0.0, 1.5, 0.0])  # not exactly PX again
        cap = rig.capture(jog)
        reported = cap.tcp_reported
        if mistake == "py_along_x" and i == 2:
            reported = tcp.copy()  # the operator typed the intended Y move
        if mistake == "sign_flip" and i == 2:
            reported = 2 * np.asarray(station_tcps[0], float) - cap.tcp_reported
        if mistake == "stale_tcp" and i == 2:  # an old pushed TCP, far away
            reported = reported + np.array([120.0, -90.0, 0.0])
        cloud = cap.cloud / 1000.0 if mistake == "metres_as_mm" else cap.cloud
        if mistake == "inches_as_mm":
            cloud = cap.cloud / 25.4
        if mistake == "left_handed":
            cloud = cap.cloud * np.array([-1.0, 1.0, 1.0], np.float32)
        session.stations.append(Station(name, reported, cloud, cap.image))
        truth["stations"].append(_station_truth(name, cap))
    if mistake == "stations_swapped":
        px, py = session.stations[1], session.stations[2]
        px.tcp, py.tcp = py.tcp.copy(), px.tcp.copy()
    if mistake == "copied_tcp":
        session.stations[2].tcp = session.stations[1].tcp.copy()

    if verification:
        rig.move_board(rig.random_board_pose())
        truth["verification_board2base"] = rig.board2base.tolist()
        truth["verification_corners_base"] = {
            k: rig.true_corner_base(k).tolist() for k in CORNER_NAMES
        }
        centred = rig.tcp_centred()
        truth["verification_tcp_centred"] = centred.tolist()
        touch_all(session.verification_touches)
        if verification_tcps is None:
            verification_tcps = list(verification_station_tcps(centred).values())
        truth["verification_stations"] = []
        for i, tcp in enumerate(verification_tcps):
            name = f"V{i + 1}"
            cap = rig.capture(check_point3(tcp, name=f"station {name} tcp"))
            session.verification_stations.append(
                Station(name, cap.tcp_reported, cap.cloud, cap.image)
            )
            truth["verification_stations"].append(_station_truth(name, cap))
    return session, truth
