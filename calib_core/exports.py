"""Hand-over formats of a solved calibration: json, yaml-opencv, csv, matrix, ros2, conventions.

Every format carries the same transform, ``cam2tool`` (the paper's ^T_C H): it maps a point in
the camera frame (the frame the 3D camera delivers its point cloud in) to the tool frame,
``p_tool = R·p_cam + T``, millimetres. For a gantry the tool frame has the base's axes with its
origin at the TCP (docs/conventions.md). Read as a pose, it is the camera's pose in the tool
frame, which is what robot controllers ("tool/camera frame on the flange") and ROS
(``parent = tool``, ``child = camera``) expect. With systematic-error corrections the map the
server applies to raw camera points is the affine ``camera_to_commanded`` instead: json and
yaml-opencv carry it beside cam2tool, the rigid-only formats (:data:`RIGID_ONLY_FORMATS`)
refuse (:func:`check_rigid_export`).

Rotations are given from the proper rotation nearest to ``R`` (``nearest_rotation``): the
``paper`` method does not orthogonalize R, and a quaternion or Euler angles cannot hold the
non-orthogonal part. The matrix formats (json ``cam2tool``, yaml-opencv, matrix) give ``R`` as
solved; json also states ``orthonormality_error``.

Formats (:data:`EXPORT_FORMATS`), all text, see docs/exports.md:

- ``json`` — our schema ``gantrycal.calibration`` version :data:`JSON_SCHEMA_VERSION`.
- ``yaml-opencv`` — written by ``cv2.FileStorage`` itself, so ``cv2.FileStorage`` reads it.
- ``csv`` — one verification point per line (paper eq. 21 errors, base axes, mm).
- ``matrix`` — the 4×4 as plain text (``numpy.loadtxt`` reads it; ``#`` lines are comments).
- ``ros2`` — a ``static_transform_publisher`` command and a URDF fixed joint (metres, rad).
- ``conventions`` — the rotation in robot-controller conventions (:data:`CONVENTIONS`).
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal, get_args

import cv2
import numpy as np

from . import __version__, catalog
from .errors import InvalidInputError
from .jsonable import jsonable
from .session import Session
from .solve import SolveResult
from .transforms import (
    euler_from_rotation,
    nearest_rotation,
    quat_from_rotation,
    rotation_from_euler,
    rotation_from_quat,
    rotation_from_rotvec,
    rotvec_from_rotation,
)
from .verify import VerificationResult

ExportFormat = Literal["json", "yaml-opencv", "csv", "matrix", "ros2", "conventions"]
EXPORT_FORMATS: tuple[str, ...] = get_args(ExportFormat)
JSON_SCHEMA = "gantrycal.calibration"
JSON_SCHEMA_VERSION = 1

#: media type and file suffix per format (for downloads)
MEDIA_TYPES = {
    "json": "application/json",
    "yaml-opencv": "application/x-yaml",
    "csv": "text/csv",
    "matrix": "text/plain",
    "ros2": "text/plain",
    "conventions": "text/plain",
}
FILE_SUFFIXES = {
    "json": ".json",
    "yaml-opencv": ".yml",
    "csv": ".csv",
    "matrix": ".txt",
    "ros2": ".ros2.txt",
    "conventions": ".conventions.txt",
}

#: formats that hold only the rigid cam2tool: no place for the affine camera_to_commanded that
#: systematic-error corrections give, so they refuse such a calibration (json and yaml-opencv
#: carry it; csv holds verification errors only)
RIGID_ONLY_FORMATS: tuple[str, ...] = ("matrix", "ros2", "conventions")

DEFAULT_PARENT_FRAME = "tool0"
DEFAULT_CHILD_FRAME = "camera_optical_frame"

FRAMES = {
    "camera": "the frame of the 3D camera's point cloud (x right, y down, z along the optical "
    "axis for a pinhole camera)",
    "tool": "the gantry tool frame: the base axes, origin at the TCP (a gantry does not rotate "
    "its tool)",
    "base": "the gantry's axes as the controller reports them, origin at TCP zero",
    "cam2tool": "maps camera-frame points to the tool frame: p_tool = R·p_cam + T; "
    "equivalently the camera's pose in the tool frame",
}
UNITS = {"length": "mm", "angle": "deg", "rotation_vector": "rad", "quaternion": "unit"}


class AffineNotExportableError(InvalidInputError):
    """A calibration with corrections asked for in a format that holds only a rigid transform."""

    code = "affine_not_exportable"


def check_rigid_export(result: SolveResult, fmt: str) -> None:
    """Refuse a rigid-only format (:data:`RIGID_ONLY_FORMATS`) when corrections make the
    run-time map ``camera_to_commanded`` differ from ``cam2tool``.

    Raises
    ------
    AffineNotExportableError
        The format would hand over cam2tool while the calibration applies another map.
    """
    if fmt not in RIGID_ONLY_FORMATS or not result.options.get("corrections"):
        return
    if np.array_equal(result.camera_to_commanded(), np.asarray(result.cam2tool, float)):
        return
    raise AffineNotExportableError(
        field="format", format=fmt,
        message_code="err_export_affine", params={"format": fmt},
        hint_code="hint_export_affine")


# --------------------------------------------------------------------------------------------
# robot conventions


@dataclass(frozen=True)
class Convention:
    """One way of writing a rotation: ``key``, value ``labels``, ``unit``; its title, formula
    and who uses it are catalog texts (``convention_<key>_title|formula|used_by``: English in
    the export files, the operator's language in the report)."""

    key: str
    labels: tuple[str, ...]
    unit: str

    def text(self, part: str, lang: str = catalog.DEFAULT_LANG) -> str:
        """``part`` (``title``, ``formula``, ``used_by``) in ``lang``."""
        return catalog.render(f"convention_{self.key}_{part}", lang=lang)

    @property
    def title(self) -> str:
        return self.text("title")

    @property
    def formula(self) -> str:
        return self.text("formula")

    @property
    def used_by(self) -> str:
        return self.text("used_by")


#: the robot-controller conventions, in the order the files list them
CONVENTIONS: tuple[Convention, ...] = (
    Convention("euler_zyx_intrinsic", ("A", "B", "C"), "deg"),
    Convention("euler_xyz_fixed", ("W", "P", "R"), "deg"),
    Convention("euler_xyz_intrinsic", ("Rx", "Ry", "Rz"), "deg"),
    Convention("quaternion_wxyz", ("w", "x", "y", "z"), "1"),
    Convention("quaternion_xyzw", ("x", "y", "z", "w"), "1"),
    Convention("axis_angle", ("rx", "ry", "rz"), "rad"),
)
CONVENTION_KEYS = tuple(c.key for c in CONVENTIONS)

#: the Euler conventions of :data:`CONVENTIONS` → :func:`calib_core.transforms.euler_from_rotation`
EULER_CONVENTIONS = {"euler_zyx_intrinsic": "ZYX_intrinsic", "euler_xyz_fixed": "XYZ_fixed",
                     "euler_xyz_intrinsic": "XYZ_intrinsic"}


def convention_values(R, key: str) -> np.ndarray:
    """The rotation ``R`` (3, 3) written in convention ``key`` (see :data:`CONVENTIONS`).

    The nearest proper rotation of ``R`` is used. Quaternions have w ≥ 0; axis-angle has
    angle ≤ π.

    Raises
    ------
    InvalidInputError
        Unknown key or a matrix that is not 3×3.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InvalidInputError(message_code="err_matrix_finite_shape",
                                params={"name": "rotation", "shape": "3×3",
                                        "actual": str(R.shape)})
    R = nearest_rotation(R)
    if key in EULER_CONVENTIONS:
        return euler_from_rotation(R, EULER_CONVENTIONS[key])
    if key == "quaternion_wxyz":
        return quat_from_rotation(R)
    if key == "quaternion_xyzw":
        return np.roll(quat_from_rotation(R), -1)
    if key == "axis_angle":
        return rotvec_from_rotation(R)
    raise InvalidInputError(message_code="err_export_convention", params={"key": repr(key)},
                                hint_code="hint_export_convention",
                                hint_params={"keys": list(CONVENTION_KEYS)})


def rotation_from_convention(values, key: str) -> np.ndarray:
    """Inverse of :func:`convention_values`: (3, 3) rotation from the values of ``key``.

    Raises
    ------
    InvalidInputError
        Unknown key or the wrong number of values.
    """
    v = np.asarray(values, dtype=float).ravel()
    n = 4 if key.startswith("quaternion") else 3
    if v.size != n or not np.all(np.isfinite(v)):
        raise InvalidInputError(message_code="err_convention_values",
                                params={"key": key, "n": str(n), "values": str(v.tolist())})
    if key == "euler_zyx_intrinsic":
        return rotation_from_euler(v, "ZYX_intrinsic")
    if key == "euler_xyz_fixed":
        return rotation_from_euler(v, "XYZ_fixed")
    if key == "euler_xyz_intrinsic":
        return rotation_from_euler(v, "XYZ_intrinsic")
    if key == "quaternion_wxyz":
        return rotation_from_quat(v)
    if key == "quaternion_xyzw":
        return rotation_from_quat(np.roll(v, 1))
    if key == "axis_angle":
        return rotation_from_rotvec(v)
    raise InvalidInputError(message_code="err_export_convention", params={"key": repr(key)},
                                hint_code="hint_export_convention",
                                hint_params={"keys": list(CONVENTION_KEYS)})


def robot_conventions(cam2tool) -> dict[str, Any]:
    """cam2tool in every convention: ``{"translation_mm", "translation_m", key: {...}}``."""
    M = _check_matrix(cam2tool)
    out: dict[str, Any] = {
        "translation_mm": M[:3, 3].tolist(),
        "translation_m": (M[:3, 3] / 1000.0).tolist(),
    }
    for c in CONVENTIONS:
        out[c.key] = {
            "labels": list(c.labels),
            "values": convention_values(M[:3, :3], c.key).tolist(),
            "unit": c.unit,
            "formula": c.formula,
            "used_by": c.used_by,
        }
    rv = np.asarray(out["axis_angle"]["values"])
    angle = float(np.linalg.norm(rv))
    out["axis_angle"]["angle_deg"] = math.degrees(angle)
    out["axis_angle"]["axis"] = (rv / angle).tolist() if angle > 0 else [0.0, 0.0, 1.0]
    return out


# --------------------------------------------------------------------------------------------
# helpers


def _check_matrix(cam2tool) -> np.ndarray:
    M = np.asarray(cam2tool, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise InvalidInputError(message_code="err_matrix_finite_shape",
                                params={"name": "cam2tool", "shape": "4×4",
                                        "actual": str(M.shape)},
                                actual_shape=list(M.shape))
    return M


def _timestamp(created: datetime | None) -> str:
    created = created or datetime.now(UTC)
    return created.isoformat(timespec="seconds")


def _session_info(session: Session | None) -> dict[str, Any]:
    meta = dict(session.meta) if session is not None else {}
    return {k: meta.get(k) for k in ("robot_id", "camera_id", "operator")}


# --------------------------------------------------------------------------------------------
# formats


def to_json_dict(
    result: SolveResult,
    *,
    verification: VerificationResult | None = None,
    session: Session | None = None,
    created: datetime | None = None,
) -> dict[str, Any]:
    """The ``json`` export as a dict (schema ``gantrycal.calibration`` v1, docs/exports.md)."""
    M = _check_matrix(result.cam2tool)
    R = nearest_rotation(M[:3, :3])
    conv = robot_conventions(M)
    d: dict[str, Any] = {
        "schema": JSON_SCHEMA,
        "version": JSON_SCHEMA_VERSION,
        "software": {"name": "gantrycal", "version": __version__},
        "created": _timestamp(created),
        "units": UNITS,
        "frames": FRAMES,
        "session": _session_info(session),
        "board": session.board.to_dict() if session is not None else None,
        "method": result.method,
        "lift": result.options.get("lift"),
        "cam2tool": M.tolist(),
        "orthonormality_error": float(np.abs(M[:3, :3] - R).max()),
        "translation_mm": M[:3, 3].tolist(),
        "rotation": {
            "quaternion_wxyz": conv["quaternion_wxyz"]["values"],
            "euler_zyx_intrinsic_deg": conv["euler_zyx_intrinsic"]["values"],
            "euler_xyz_fixed_deg": conv["euler_xyz_fixed"]["values"],
            "rotation_vector_rad": conv["axis_angle"]["values"],
        },
        "uncertainty_1sigma": {
            "rotation_deg": np.asarray(result.rotation_sigma_deg, float).tolist(),
            "rotation_axes": "small rotations about tool x, y, z",
            "translation_mm": np.asarray(result.translation_sigma_mm, float).tolist(),
        },
        "camera_rms_mm": result.camera_rms_mm,
        "stations_used": list(result.stations_used),
        "touch_residuals": [t.to_dict() for t in result.touch_residuals],
        "diagnostics": [dg.to_dict() for dg in result.diagnostics],
        "warnings": list(result.warnings),
        "verification": verification.to_dict() if verification is not None else None,
        # systematic-error corrections (docs/systematics.md): null when none were requested;
        # camera_to_commanded maps raw camera points to commanded tool offsets (= cam2tool
        # without corrections)
        "corrections": result.options.get("corrections"),
        "camera_to_commanded": result.camera_to_commanded().tolist(),
    }
    return jsonable(d)


def to_json(result: SolveResult, **kw) -> str:
    """``json`` export text (strict JSON: non-finite numbers become null)."""
    return json.dumps(to_json_dict(result, **kw), indent=2, ensure_ascii=False,
                      allow_nan=False) + "\n"


def to_yaml_opencv(
    result: SolveResult, *, session: Session | None = None, created: datetime | None = None
) -> str:
    """OpenCV FileStorage YAML: ``cam2tool`` 4×4 (CV_64F), ``R``, ``T`` (mm), sigmas, meta.

    Written by ``cv2.FileStorage`` in memory, so it is exactly what OpenCV reads.
    """
    M = _check_matrix(result.cam2tool)
    fs = cv2.FileStorage(".yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("schema", JSON_SCHEMA)
    fs.write("version", JSON_SCHEMA_VERSION)
    fs.write("software_version", __version__)
    fs.write("created", _timestamp(created))
    fs.write("units", "mm")
    fs.write("convention", "p_tool = cam2tool * p_cam (camera frame to tool frame)")
    fs.write("method", str(result.method))
    fs.write("lift", str(result.options.get("lift", "")))
    for k, v in _session_info(session).items():
        if v is not None:
            fs.write(k, str(v))
    fs.write("cam2tool", M)
    fs.write("R", M[:3, :3].copy())
    fs.write("T", M[:3, 3].reshape(3, 1).copy())
    fs.write("quaternion_wxyz", quat_from_rotation(nearest_rotation(M[:3, :3])).reshape(4, 1))
    fs.write("rotation_sigma_deg", np.asarray(result.rotation_sigma_deg, float).reshape(3, 1))
    fs.write("translation_sigma_mm",
             np.asarray(result.translation_sigma_mm, float).reshape(3, 1))
    corr = result.options.get("corrections")
    if corr:  # the run-time map of raw camera points (docs/systematics.md)
        fs.write("corrections_note", "systematic-error corrections applied: map raw camera "
                 "points with camera_to_commanded (p_commanded = M * p_cam + tcp), not cam2tool")
        fs.write("sensor_scale_ppm", float(corr["sensor_scale_ppm"]))
        fs.write("axis_matrix", np.asarray(corr["axis_matrix"], float))
        fs.write("camera_to_commanded", result.camera_to_commanded())
    return fs.releaseAndGetString()


CSV_COLUMNS = ("station", "corner", "index", "error_x_mm", "error_y_mm", "error_z_mm",
               "error_norm_mm")


def to_csv(verification: VerificationResult | None) -> str:
    """Verification points (paper eq. 21): one row per (station, touched circle), base axes mm.

    Raises
    ------
    InvalidInputError
        When there is no verification (the session has no verification stations/touches).
    """
    if verification is None:
        raise InvalidInputError(message_code="err_export_csv_no_verification",
                                hint_code="hint_export_csv_no_verification", field="format")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for p in verification.points:
        e = np.asarray(p.error_mm, float)
        w.writerow([p.station, p.label, p.index, *(repr(float(x)) for x in e),
                    repr(p.norm_mm)])
    return buf.getvalue()


def _say(code: str, lang: str, **params: Any) -> str:
    """A comment line's text in ``lang`` from the sentence catalog."""
    return catalog.render(code, params, lang)


def to_matrix(result: SolveResult, *, lang: str = "en") -> str:
    """cam2tool as 4 lines of 4 numbers (mm), with ``#`` comment lines naming the convention
    (in ``lang``)."""
    M = _check_matrix(result.cam2tool)
    lines = [
        "# " + _say("export_matrix_head", lang),
        "# " + _say("export_software_method", lang, version=__version__, method=result.method),
    ]
    # 15 decimals for the rotation, 12 for the translation (mm): both near double precision
    lines += [" ".join([*(f"{x: .15f}" for x in row[:3]), f"{row[3]: .12f}"]) for row in M]
    return "\n".join(lines) + "\n"


def _check_frame(name: str, what: str) -> str:
    ok = name and all(ch.isalnum() or ch in "_/-." for ch in name) and not name[0].isdigit()
    if not ok:
        raise InvalidInputError(
            message_code="err_export_ros_frame", params={"what": what, "name": repr(name)},
            hint_code="hint_export_ros_frame", field=what.replace(" ", "_"),
        )
    return name


def to_ros2(
    result: SolveResult,
    *,
    parent_frame: str = DEFAULT_PARENT_FRAME,
    child_frame: str = DEFAULT_CHILD_FRAME,
    lang: str = "en",
) -> str:
    """ROS 2: ``static_transform_publisher`` command (quaternion) and a URDF fixed joint (rpy).

    Metres and radians (REP 103). ``parent_frame`` is the tool frame, ``child_frame`` the frame
    of the camera's point cloud; the transform is the child's pose in the parent.

    Raises
    ------
    InvalidInputError
        A frame name with spaces or characters ROS does not accept.
    """
    parent = _check_frame(parent_frame, "parent frame")
    child = _check_frame(child_frame, "child frame")
    M = _check_matrix(result.cam2tool)
    R = nearest_rotation(M[:3, :3])
    t_m = M[:3, 3] / 1000.0
    qx, qy, qz, qw = convention_values(R, "quaternion_xyzw")
    roll, pitch, yaw = np.radians(convention_values(R, "euler_xyz_fixed"))
    x, y, z = t_m
    f = "{:.9f}".format
    g = "{:.12f}".format
    joint = f"{parent}_to_{child}".replace("/", "_")
    return (
        f"# {_say('export_ros2_head', lang, version=__version__, parent=parent, child=child)}\n"
        f"# {_say('export_ros2_quaternion', lang)}\n"
        f"ros2 run tf2_ros static_transform_publisher --x {f(x)} --y {f(y)} --z {f(z)} "
        f"--qx {g(qx)} --qy {g(qy)} --qz {g(qz)} --qw {g(qw)} "
        f"--frame-id {parent} --child-frame-id {child}\n"
        f"# {_say('export_ros2_rpy', lang)}\n"
        f"# ros2 run tf2_ros static_transform_publisher --x {f(x)} --y {f(y)} --z {f(z)} "
        f"--roll {g(roll)} --pitch {g(pitch)} --yaw {g(yaw)} "
        f"--frame-id {parent} --child-frame-id {child}\n"
        "\n"
        f"<!-- {_say('export_urdf_comment', lang)} -->\n"
        f'<joint name="{joint}" type="fixed">\n'
        f'  <parent link="{parent}"/>\n'
        f'  <child link="{child}"/>\n'
        f'  <origin xyz="{f(x)} {f(y)} {f(z)}" rpy="{g(roll)} {g(pitch)} {g(yaw)}"/>\n'
        "</joint>\n"
    )


def to_conventions(result: SolveResult, *, lang: str = "en") -> str:
    """cam2tool's rotation in every robot convention, as ``key = v1 v2 v3  # note`` lines (the
    head comments in ``lang``)."""
    M = _check_matrix(result.cam2tool)
    conv = robot_conventions(M)
    t = M[:3, 3]
    lines = [
        "# " + _say("export_conventions_head", lang, version=__version__),
        "# " + _say("export_conventions_note", lang),
        f"translation_mm = {t[0]:.6f} {t[1]:.6f} {t[2]:.6f}  # X, Y, Z",
        f"translation_m = {t[0] / 1e3:.9f} {t[1] / 1e3:.9f} {t[2] / 1e3:.9f}  # X, Y, Z (UR, ROS)",
    ]
    for c in CONVENTIONS:
        v = conv[c.key]["values"]
        fmt = "{:.9f}" if c.unit == "deg" else "{:.12f}"
        vals = " ".join(fmt.format(x) for x in v)
        lines.append(f"{c.key} = {vals}  # {', '.join(c.labels)} [{c.unit}]: "
                     f"{c.text('formula', lang)}; {c.text('used_by', lang)}")
    aa = conv["axis_angle"]
    ax = " ".join(f"{x:.12f}" for x in aa["axis"])
    lines.append(f"axis_angle_deg = {aa['angle_deg']:.9f} {ax}  "
                 f"# {_say('export_axis_angle_note', lang)}")
    return "\n".join(lines) + "\n"


def export_text(
    fmt: str,
    result: SolveResult,
    *,
    verification: VerificationResult | None = None,
    session: Session | None = None,
    parent_frame: str = DEFAULT_PARENT_FRAME,
    child_frame: str = DEFAULT_CHILD_FRAME,
    created: datetime | None = None,
    lang: str = "en",
) -> str:
    """One export as text. ``fmt`` is one of :data:`EXPORT_FORMATS`.

    ``lang`` (``en``, ``zh-CN``): the language of the human-readable comment lines (matrix, ros2,
    conventions); keys and values that programs read (json, yaml-opencv, csv) stay English.

    Raises
    ------
    InvalidInputError
        Unknown format; ``csv`` without verification; bad ROS frame names.
    AffineNotExportableError
        A rigid-only format of a calibration solved with corrections (:func:`check_rigid_export`).
    """
    check_rigid_export(result, fmt)
    if fmt == "json":
        return to_json(result, verification=verification, session=session, created=created)
    if fmt == "yaml-opencv":
        return to_yaml_opencv(result, session=session, created=created)
    if fmt == "csv":
        return to_csv(verification)
    lang = catalog.normalize_lang(lang)
    if fmt == "matrix":
        return to_matrix(result, lang=lang)
    if fmt == "ros2":
        return to_ros2(result, parent_frame=parent_frame, child_frame=child_frame, lang=lang)
    if fmt == "conventions":
        return to_conventions(result, lang=lang)
    raise InvalidInputError(
        message_code="err_export_format", params={"format": repr(fmt)},
        hint_code="hint_export_format", hint_params={"formats": list(EXPORT_FORMATS)},
        field="format",
    )


def export_outcome(outcome, fmt: str, *, session: Session | None = None, **kw) -> str:
    """:func:`export_text` of a :class:`calib_core.pipeline.CalibrationOutcome`.

    ``created`` (in ``kw``) dates json and yaml-opencv; give the stored solve time so the same
    calibration exports byte-identically every time (default: now).
    """
    return export_text(fmt, outcome.result, verification=outcome.verification, session=session,
                       **kw)
