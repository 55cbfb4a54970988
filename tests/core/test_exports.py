"""Exports: every format parsed back and compared numerically; conventions round-trip to 1e-9."""

from __future__ import annotations

import csv
import io
import json
import math
import re
import shlex
import xml.etree.ElementTree as ET
from datetime import UTC, datetime

import cv2
import numpy as np
import pytest

from calib_core import __version__
from calib_core.errors import InvalidInputError
from calib_core.exports import (
    CONVENTION_KEYS,
    CSV_COLUMNS,
    EXPORT_FORMATS,
    JSON_SCHEMA,
    convention_values,
    export_outcome,
    export_text,
    robot_conventions,
    rotation_from_convention,
    to_json_dict,
)
from calib_core.solve import SolveResult, TouchResidual
from calib_core.transforms import rotation_from_rotvec, transform_from

# ---------------------------------------------------------------------------------------------
# independent elementary rotations (not calib_core's), so a convention mix-up cannot cancel out


def rx(deg):
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def ry(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def rz(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def quat_wxyz_to_R(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotvec_to_R(v):
    v = np.asarray(v, float)
    th = np.linalg.norm(v)
    if th == 0:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


INDEPENDENT = {
    "euler_zyx_intrinsic": lambda v: rz(v[0]) @ ry(v[1]) @ rx(v[2]),  # A, B, C
    "euler_xyz_fixed": lambda v: rz(v[2]) @ ry(v[1]) @ rx(v[0]),  # W, P, R
    "euler_xyz_intrinsic": lambda v: rx(v[0]) @ ry(v[1]) @ rz(v[2]),
    "quaternion_wxyz": lambda v: quat_wxyz_to_R(*v),
    "quaternion_xyzw": lambda v: quat_wxyz_to_R(v[3], v[0], v[1], v[2]),
    "axis_angle": rotvec_to_R,
}


def make_result(R, T=(35.4, -59.7, 121.3), *, sigma_r=(0.01, 0.02, 0.03),
                sigma_t=(0.05, 0.06, 0.07)) -> SolveResult:
    return SolveResult(
        method="lsq",
        cam2tool=transform_from(R, T),
        rotation_sigma_deg=np.asarray(sigma_r, float),
        translation_sigma_mm=np.asarray(sigma_t, float),
        touch_residuals=[TouchResidual("A", 0, np.array([0.01, -0.02, 0.0]), 1.0)],
        camera_rms_mm=0.001,
        stations_used=["P0", "PX", "PY"],
        options={"lift": "plane"},
    )


def random_rotations(n, seed=3):
    rng = np.random.default_rng(seed)
    return [rotation_from_rotvec(rng.normal(size=3) * 1.5) for _ in range(n)]


def gimbal_rotations():
    """Rotations at and near the gimbal lock of each Euler family (middle angle ±90°)."""
    out = []
    for delta in (0.0, 1e-13, 1e-10, 1e-8, 1e-6, 4e-5, 1e-4, 1e-2):
        d = math.degrees(delta)
        for sign in (1, -1):
            b = sign * (90.0 - d)
            out.append(rz(37.0) @ ry(b) @ rx(-123.0))  # ZYX / XYZ fixed lock
            out.append(rx(-61.0) @ ry(b) @ rz(152.0))  # XYZ intrinsic lock
    return out


# ---------------------------------------------------------------------------------------------
# conventions


@pytest.mark.parametrize("key", CONVENTION_KEYS)
def test_convention_round_trip_random_and_gimbal_lock(key):
    for R in random_rotations(40) + gimbal_rotations():
        v = convention_values(R, key)
        back = rotation_from_convention(v, key)
        assert np.abs(back - R).max() < 1e-9, (key, v)
        # and the meaning of the numbers, checked with formulas written independently here
        assert np.abs(INDEPENDENT[key](v) - R).max() < 1e-9, (key, v)


def test_convention_ranges_and_known_values():
    R = rz(30.0) @ ry(-20.0) @ rx(175.0)
    np.testing.assert_allclose(convention_values(R, "euler_zyx_intrinsic"), [30, -20, 175],
                               atol=1e-12)
    np.testing.assert_allclose(convention_values(R, "euler_xyz_fixed"), [175, -20, 30],
                               atol=1e-12)
    q = convention_values(R, "quaternion_wxyz")
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-15
    np.testing.assert_allclose(convention_values(R, "quaternion_xyzw"), np.roll(q, -1))
    assert np.linalg.norm(convention_values(R, "axis_angle")) <= math.pi + 1e-15
    # 180° about x: angle exactly π, axis x
    np.testing.assert_allclose(convention_values(rx(180.0), "axis_angle"), [math.pi, 0, 0],
                               atol=1e-12)


def test_euler_exact_at_gimbal_lock_values():
    # at B = +90° only A − C is defined; the last angle is reported 0
    a, b, c = convention_values(rz(37.0) @ ry(90.0) @ rx(-123.0), "euler_zyx_intrinsic")
    assert abs(b - 90.0) < 1e-6
    assert np.abs(rz(a) @ ry(b) @ rx(c) - rz(37.0) @ ry(90.0) @ rx(-123.0)).max() < 1e-12


@pytest.mark.parametrize("bad", ["euler_zyx", "abc", ""])
def test_unknown_convention_raises(bad):
    with pytest.raises(InvalidInputError, match="unknown"):
        convention_values(np.eye(3), bad)
    with pytest.raises(InvalidInputError, match="unknown"):
        rotation_from_convention([0, 0, 0], bad)


def test_convention_value_count_checked():
    with pytest.raises(InvalidInputError, match="needs 4"):
        rotation_from_convention([1, 0, 0], "quaternion_wxyz")


def _parse_conventions(text):
    vals = {}
    for line in text.splitlines():
        if line.startswith("#") or not line.strip():
            continue
        key, rest = line.split("=", 1)
        vals[key.strip()] = np.array([float(x) for x in rest.split("#")[0].split()])
    return vals


def test_conventions_export_text_round_trips_near_lock():
    for R in random_rotations(5) + gimbal_rotations():
        text = export_text("conventions", make_result(R))
        vals = _parse_conventions(text)
        np.testing.assert_allclose(vals["translation_mm"], [35.4, -59.7, 121.3], atol=1e-6)
        np.testing.assert_allclose(vals["translation_m"], [0.0354, -0.0597, 0.1213], atol=1e-9)
        for key in CONVENTION_KEYS:
            assert np.abs(INDEPENDENT[key](vals[key]) - R).max() < 1e-9, key
        angle_deg, *axis = vals["axis_angle_deg"]
        assert np.abs(rotvec_to_R(np.radians(angle_deg) * np.array(axis)) - R).max() < 1e-9


def test_docs_worked_example_matches():
    """docs/exports.md quotes the conventions of this matrix: keep them in sync."""
    from pathlib import Path

    R = rz(30.0) @ ry(-20.0) @ rx(175.0)
    conv = robot_conventions(transform_from(R, [35.4, -59.7, 121.3]))
    doc = (Path(__file__).resolve().parents[2] / "docs" / "exports.md").read_text("utf-8")
    for key, digits in (("euler_zyx_intrinsic", 4), ("euler_xyz_fixed", 4),
                        ("euler_xyz_intrinsic", 4), ("quaternion_wxyz", 6),
                        ("quaternion_xyzw", 6), ("axis_angle", 6)):
        shown = " ".join(f"{v:.{digits}f}" for v in conv[key]["values"])
        assert shown in doc, (key, shown)


# ---------------------------------------------------------------------------------------------
# the real pipeline's outcome


_FIXED = datetime(2026, 12, 13, 9, 30, tzinfo=UTC)


@pytest.fixture(scope="module")
def solved():
    from calib_core.pipeline import calibrate
    from calib_core.simulate import simulate_session

    session, truth = simulate_session(11)
    session.meta.update({"robot_id": "gantry-7", "camera_id": "cam-3", "operator": "J. Doe"})
    return session, calibrate(session), truth


def test_every_format_is_text(solved):
    session, outcome, _ = solved
    for fmt in EXPORT_FORMATS:
        text = export_outcome(outcome, fmt, session=session)
        assert isinstance(text, str) and text.endswith("\n") and len(text) > 50


def test_json_schema_and_values(solved):
    session, outcome, _ = solved
    d = json.loads(export_outcome(outcome, "json", session=session))
    assert d["schema"] == JSON_SCHEMA and d["version"] == 1
    assert d["software"] == {"name": "gantrycal", "version": __version__}
    assert d["units"]["length"] == "mm" and d["units"]["angle"] == "deg"
    assert set(d["frames"]) >= {"camera", "tool", "base", "cam2tool"}
    assert d["session"] == {"robot_id": "gantry-7", "camera_id": "cam-3", "operator": "J. Doe"}
    assert d["board"] == session.board.to_dict()
    assert d["method"] == "lsq" and d["lift"] == "plane"
    M = outcome.result.cam2tool
    np.testing.assert_array_equal(np.array(d["cam2tool"]), M)  # floats survive JSON exactly
    R = M[:3, :3]
    rot = d["rotation"]
    assert np.abs(INDEPENDENT["quaternion_wxyz"](rot["quaternion_wxyz"]) - R).max() < 1e-12
    assert np.abs(INDEPENDENT["euler_zyx_intrinsic"](rot["euler_zyx_intrinsic_deg"]) - R).max() \
        < 1e-12
    assert np.abs(INDEPENDENT["euler_xyz_fixed"](rot["euler_xyz_fixed_deg"]) - R).max() < 1e-12
    assert np.abs(rotvec_to_R(rot["rotation_vector_rad"]) - R).max() < 1e-12
    np.testing.assert_array_equal(d["uncertainty_1sigma"]["translation_mm"],
                                  outcome.result.translation_sigma_mm)
    v = d["verification"]
    assert v["passed"] == outcome.verification.passed
    assert len(v["points"]) == len(outcome.verification.points)
    np.testing.assert_array_equal([p["error_mm"] for p in v["points"]],
                                  [p.error_mm for p in outcome.verification.points])


def test_json_is_strict_when_sigma_unknown():
    r = make_result(np.eye(3), sigma_r=(np.nan,) * 3, sigma_t=(np.inf,) * 3)
    text = export_text("json", r)
    assert "NaN" not in text and "Infinity" not in text
    d = json.loads(text)
    assert d["uncertainty_1sigma"]["rotation_deg"] == [None, None, None]
    assert d["verification"] is None and d["session"]["robot_id"] is None


def test_yaml_opencv_read_back_by_filestorage(solved, tmp_path):
    session, outcome, _ = solved
    p = tmp_path / "cam2tool.yml"
    p.write_text(export_outcome(outcome, "yaml-opencv", session=session))
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    M = fs.getNode("cam2tool").mat()
    assert M.shape == (4, 4) and M.dtype == np.float64
    np.testing.assert_array_equal(M, outcome.result.cam2tool)  # %.17g: exact
    np.testing.assert_array_equal(fs.getNode("R").mat(), outcome.result.cam2tool[:3, :3])
    np.testing.assert_array_equal(fs.getNode("T").mat().ravel(), outcome.result.cam2tool[:3, 3])
    q = fs.getNode("quaternion_wxyz").mat().ravel()
    assert np.abs(quat_wxyz_to_R(*q) - M[:3, :3]).max() < 1e-12
    np.testing.assert_allclose(fs.getNode("translation_sigma_mm").mat().ravel(),
                               outcome.result.translation_sigma_mm, rtol=1e-15)
    assert fs.getNode("units").string() == "mm"
    assert fs.getNode("method").string() == "lsq"
    assert fs.getNode("robot_id").string() == "gantry-7"
    assert fs.getNode("version").real() == 1
    fs.release()


def test_csv_verification_points(solved):
    _, outcome, _ = solved
    text = export_outcome(outcome, "csv")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert tuple(rows[0].keys()) == CSV_COLUMNS
    pts = outcome.verification.points
    assert len(rows) == len(pts)
    for row, p in zip(rows, pts, strict=True):
        assert row["station"] == p.station and row["corner"] == p.label
        assert int(row["index"]) == p.index
        e = np.array([float(row[f"error_{a}_mm"]) for a in "xyz"])
        np.testing.assert_array_equal(e, p.error_mm)
        assert float(row["error_norm_mm"]) == pytest.approx(np.linalg.norm(e), rel=1e-15)


def test_csv_without_verification_raises():
    with pytest.raises(InvalidInputError, match="no verification points"):
        export_text("csv", make_result(np.eye(3)))


def test_matrix_text(solved):
    _, outcome, _ = solved
    M = np.loadtxt(io.StringIO(export_outcome(outcome, "matrix")), comments="#")
    assert M.shape == (4, 4)
    np.testing.assert_allclose(M, outcome.result.cam2tool, rtol=0, atol=1e-12)


def test_comment_lines_in_the_operators_language(solved):
    """zh-CN changes only the human-readable comment lines: the numbers and commands are the
    same bytes, the json/yaml/csv exports are identical."""

    session, outcome, _ = solved
    for fmt in EXPORT_FORMATS:
        if fmt == "csv" and outcome.verification is None:
            continue
        en = export_outcome(outcome, fmt, session=session, created=_FIXED)
        zh = export_outcome(outcome, fmt, session=session, created=_FIXED, lang="zh-CN")
        if fmt in ("json", "yaml-opencv", "csv"):
            assert zh == en, fmt
            continue
        assert zh != en, fmt
        comment = re.compile(r"(#.*$|<!--.*-->)", re.M)
        assert comment.sub("", zh) == comment.sub("", en), fmt
        assert re.search(r"[\u4e00-\u9fff]", "".join(comment.findall(zh))), fmt
    M = np.loadtxt(io.StringIO(export_outcome(outcome, "matrix", lang="zh-CN")), comments="#")
    np.testing.assert_allclose(M, outcome.result.cam2tool, rtol=0, atol=1e-12)
    # the conventions' notes too (catalog convention_<key>_formula / _used_by)
    conv = export_outcome(outcome, "conventions", lang="zh-CN")
    assert "KUKA-style" not in conv and "angle ≤" not in conv and "KUKA 风格" in conv


def _ros2_args(text):
    cmd = next(line for line in text.splitlines() if line.startswith("ros2 run"))
    rpy_cmd = next(line for line in text.splitlines() if line.startswith("# ros2 run"))
    def kv(c):
        tok = shlex.split(c.lstrip("# "))
        assert tok[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
        return dict(zip(tok[4::2], tok[5::2], strict=True))
    return kv(cmd), kv(rpy_cmd)


def test_ros2_recomposes_matrix(solved):
    _, outcome, _ = solved
    text = export_outcome(outcome, "ros2", parent_frame="gantry_tool", child_frame="zivid_optical")
    M = outcome.result.cam2tool
    q, rpy = _ros2_args(text)
    assert q["--frame-id"] == "gantry_tool" and q["--child-frame-id"] == "zivid_optical"
    t_m = np.array([float(q[k]) for k in ("--x", "--y", "--z")])
    np.testing.assert_allclose(t_m * 1000.0, M[:3, 3], atol=1e-6)  # 9 decimals of metres
    Rq = quat_wxyz_to_R(*(float(q[k]) for k in ("--qw", "--qx", "--qy", "--qz")))
    assert np.abs(Rq - M[:3, :3]).max() < 1e-9
    roll, pitch, yaw = (math.degrees(float(rpy[k])) for k in ("--roll", "--pitch", "--yaw"))
    assert np.abs(rz(yaw) @ ry(pitch) @ rx(roll) - M[:3, :3]).max() < 1e-9
    # URDF joint
    xml = text[text.index("<joint"):]
    joint = ET.fromstring(xml)
    assert joint.get("type") == "fixed"
    assert joint.find("parent").get("link") == "gantry_tool"
    assert joint.find("child").get("link") == "zivid_optical"
    origin = joint.find("origin")
    xyz = np.array([float(x) for x in origin.get("xyz").split()])
    r, p, y = (math.degrees(float(x)) for x in origin.get("rpy").split())
    np.testing.assert_allclose(xyz * 1000.0, M[:3, 3], atol=1e-6)
    assert np.abs(rz(y) @ ry(p) @ rx(r) - M[:3, :3]).max() < 1e-9


def test_ros2_near_gimbal_lock():
    for R in gimbal_rotations():
        q, rpy = _ros2_args(export_text("ros2", make_result(R)))
        Rq = quat_wxyz_to_R(*(float(q[k]) for k in ("--qw", "--qx", "--qy", "--qz")))
        assert np.abs(Rq - R).max() < 1e-9
        roll, pitch, yaw = (math.degrees(float(rpy[k])) for k in ("--roll", "--pitch", "--yaw"))
        assert np.abs(rz(yaw) @ ry(pitch) @ rx(roll) - R).max() < 1e-9


@pytest.mark.parametrize("name", ["has space", "1camera", "", "cam;rm"])
def test_ros2_bad_frame_name(name):
    with pytest.raises(InvalidInputError, match="not a usable ROS frame name"):
        export_text("ros2", make_result(np.eye(3)), child_frame=name)


def test_unknown_format_raises():
    with pytest.raises(InvalidInputError, match="unknown export format 'xml'"):
        export_text("xml", make_result(np.eye(3)))


def test_non_orthonormal_paper_rotation_is_stated():
    R = rz(10.0) @ ry(5.0)
    r = make_result(R)
    r.cam2tool[:3, :3] = R * 1.0005  # the paper method does not orthogonalize
    d = to_json_dict(r)
    assert d["orthonormality_error"] > 1e-4
    np.testing.assert_array_equal(d["cam2tool"], r.cam2tool)  # matrix as solved
    assert np.abs(quat_wxyz_to_R(*d["rotation"]["quaternion_wxyz"]) - R).max() < 1e-9


# ---------------------------------------------------------------------------------------------
# CLI


@pytest.fixture(scope="module")
def bundle(solved, tmp_path_factory):
    from calib_core.formats import write_bundle

    session, _, _ = solved
    return write_bundle(session, tmp_path_factory.mktemp("bundle") / "session.zip")


def test_export_cli_json_to_file_and_matrix_to_stdout(solved, bundle, tmp_path, capsys,
                                                      monkeypatch):
    import cli.export
    from cli.main import main

    _, outcome, _ = solved
    out = tmp_path / "cal.json"
    assert main(["export", str(bundle), "--format", "json", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    # the bundle round trip is bit-exact, so the CLI's solve equals the fixture's
    np.testing.assert_allclose(np.array(d["cam2tool"]), outcome.result.cam2tool, atol=1e-9)
    assert d["session"]["operator"] == "J. Doe"
    # stdout path: reuse the solved outcome (the solve itself was exercised above)
    monkeypatch.setattr(cli.export, "_solve", lambda args: (solved[0], outcome))
    capsys.readouterr()
    assert main(["export", str(bundle), "--format", "matrix"]) == 0
    M = np.loadtxt(io.StringIO(capsys.readouterr().out), comments="#")
    np.testing.assert_allclose(M, outcome.result.cam2tool, atol=1e-12)


def test_export_cli_errors(tmp_path, capsys):
    from cli.main import main

    assert main(["export", str(tmp_path / "missing"), "--format", "json"]) == 2
    err = capsys.readouterr().err
    assert "error:" in err
    assert main(["export", str(tmp_path), "--format", "xml"]) == 2  # argparse choice
    assert "invalid choice" in capsys.readouterr().err
    assert main(["export", "--help"]) == 0
    assert re.search(r"--format", capsys.readouterr().out)
