"""Simulated rig: determinism, geometry (ground truth), noise figures, detection-ready images."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.board import Board
from calib_core.errors import InvalidInputError
from calib_core.session import Session
from calib_core.simulate import RigConfig, SimRig, simulate_session
from calib_core.transforms import invert_transform

NOISE_FREE = dict(
    depth_noise_mm=0.0,
    xy_noise_mm=0.0,
    image_noise=0.0,
    robot_repeatability_mm=0.0,
    touch_noise_mm=0.0,
)


def board2cam(rig: SimRig, tcp_actual) -> np.ndarray:
    cam2base = rig.cam2tool.copy()
    cam2base[:3, 3] += tcp_actual
    return invert_transform(cam2base) @ rig.board2base


def board_plane_distance(rig: SimRig, cap) -> np.ndarray:
    """Signed distance (mm) of every cloud point to the true board plane, (H, W)."""
    b2c = board2cam(rig, cap.tcp_actual)
    n, o = b2c[:3, 2], b2c[:3, 3]
    return (cap.cloud.astype(float) - o) @ n


def detect(image: np.ndarray) -> np.ndarray | None:
    ok, centres = cv2.findCirclesGrid(image, (4, 11), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
    return centres.reshape(-1, 2) if ok else None


def match_error_px(detected: np.ndarray, truth_px: np.ndarray) -> float:
    """Largest distance of a detected centre to its true projection (order-free, one-to-one)."""
    d = np.linalg.norm(detected[:, None, :] - truth_px[None, :, :], axis=2)
    nearest = d.argmin(axis=1)
    assert len(set(nearest.tolist())) == len(truth_px), "detections do not map one-to-one"
    return float(d.min(axis=1).max())


# ------------------------------------------------------------------ determinism


def test_same_seed_same_arrays_different_seed_different_noise():
    def run(seed):
        rig = SimRig(RigConfig(hole_fraction=0.03), seed)
        t = rig.touch(corner="B")
        cap = rig.capture(rig.config.p0_tcp)
        return t, cap

    (ta, a), (tb, b), (tc, c) = run(7), run(7), run(8)
    np.testing.assert_array_equal(ta, tb)
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.cloud, b.cloud)  # NaN in the same places
    np.testing.assert_array_equal(a.tcp_actual, b.tcp_actual)
    assert not np.array_equal(a.image, c.image)
    assert not np.array_equal(np.isnan(a.cloud), np.isnan(c.cloud))
    assert not np.array_equal(a.tcp_actual, c.tcp_actual)
    assert not np.array_equal(ta, tc)


def test_simulate_session_is_deterministic_and_json_friendly():
    s1, t1 = simulate_session(3)
    s2, t2 = simulate_session(3)
    assert json.dumps(t1) == json.dumps(t2)
    for a, b in zip(
        s1.stations + s1.verification_stations, s2.stations + s2.verification_stations, strict=True
    ):
        np.testing.assert_array_equal(a.cloud, b.cloud)
        np.testing.assert_array_equal(a.image, b.image)


# ------------------------------------------------------------------ session structure


def test_simulate_session_layout_and_truth():
    session, truth = simulate_session(11)
    assert isinstance(session, Session)
    assert [s.name for s in session.stations] == ["P0", "PX", "PY"]
    assert [t.corner for t in session.touches] == ["A", "B", "C", "D"]
    assert [s.name for s in session.verification_stations] == ["V1", "V2", "V3", "V4"]
    assert [t.corner for t in session.verification_touches] == ["A", "B", "C", "D"]
    p0 = np.array(truth["config"]["p0_tcp"])
    tcps = np.array([s.tcp for s in session.stations])
    np.testing.assert_allclose(tcps - p0, [[0, 0, 0], [40, 0, 0], [0, 40, 0]])
    v = np.array([s.tcp for s in session.verification_stations])
    assert np.ptp(v[:, 2]) == pytest.approx(60.0)  # one station at another working distance
    assert truth["verification_board2base"] != truth["board2base"]
    for st_ in truth["stations"] + truth["verification_stations"]:
        assert all(st_["visible"]), f"station {st_['name']}: board not fully in view"
        assert np.array(st_["true_centres_cam"]).shape == (44, 3)
    assert RigConfig.from_dict(truth["config"]) == RigConfig()
    json.dumps(truth)  # JSON-friendly
    # touches sit on the true corners (default noise 0.02 mm per axis)
    for t in session.touches:
        assert np.linalg.norm(t.base - truth["corners_base"][t.corner]) < 0.15


def test_extra_stations_are_named_s3_s4():
    p0 = RigConfig().p0_tcp
    tcps = [p0, p0 + [40, 0, 0], p0 + [0, 40, 0], p0 + [20, 20, 0], p0 + [0, 0, 30]]
    session, truth = simulate_session(1, station_tcps=tcps, verification=False)
    assert [s.name for s in session.stations] == ["P0", "PX", "PY", "S3", "S4"]
    assert session.verification_stations == [] and "verification_stations" not in truth


# ------------------------------------------------------------------ geometry, noise free


def test_noise_free_cloud_on_board_plane_and_oracle_exact():
    rig = SimRig(RigConfig(**NOISE_FREE), 0)
    cap = rig.capture(rig.config.p0_tcp + [3.0, -2.0, 1.0])
    dist = board_plane_distance(rig, cap)
    rng_mm = np.linalg.norm(cap.cloud, axis=2)
    on_board = np.abs(dist) < 1.0
    assert on_board.mean() > 0.2
    # float32 storage limits this to ~3e-5 mm at 470 mm: the bound is relative (1e-6 of range)
    assert np.all(np.abs(dist[on_board]) <= 1e-6 * rng_mm[on_board])
    background = ~on_board & np.isfinite(dist)
    bz = rig.config.background_z_mm
    assert np.all(np.abs(dist[background] + bz) <= 1e-6 * rng_mm[background])
    # oracle: R·c + T + tcp_actual = true base centre
    R, T = rig.cam2tool[:3, :3], rig.cam2tool[:3, 3]
    base = cap.true_centres_cam @ R.T + T + cap.tcp_actual
    np.testing.assert_allclose(base, rig.true_centres_base(), atol=1e-9)
    np.testing.assert_allclose(cap.tcp_actual, cap.tcp_reported, atol=0)


def test_noise_free_cloud_projects_back_to_its_pixel_with_distortion():
    # the cloud keeps true XYZ; the image is distorted consistently
    cfg = RigConfig(k1=-0.12, k2=0.05, **NOISE_FREE)
    rig = SimRig(cfg, 0)
    cap = rig.capture(cfg.p0_tcp)
    uv = rig.project(cap.cloud.reshape(-1, 3).astype(float)).reshape(cfg.height, cfg.width, 2)
    vv, uu = np.mgrid[0 : cfg.height, 0 : cfg.width]
    assert np.abs(uv[..., 0] - uu).max() < 1e-3
    assert np.abs(uv[..., 1] - vv).max() < 1e-3
    centres = detect(cap.image)
    assert centres is not None
    assert match_error_px(centres, cap.true_centres_px) < 0.3


@settings(max_examples=8, deadline=None)
@given(
    st.tuples(*(st.floats(-30, 30, allow_nan=False) for _ in range(2))),
    st.floats(-40, 40, allow_nan=False),
)
def test_oracle_projects_where_the_cloud_sees_the_centre(dxy, dz):
    rig = SimRig(RigConfig(**NOISE_FREE, blur_px=0.0), 5)
    cap = rig.capture(rig.config.p0_tcp + [dxy[0], dxy[1], dz])
    np.testing.assert_allclose(rig.project(cap.true_centres_cam), cap.true_centres_px, atol=1e-9)
    # the cloud at the pixel nearest a centre is within one pixel footprint of the centre
    u, v = np.rint(cap.true_centres_px).astype(int).T
    ok = cap.visible
    lifted = cap.cloud[v[ok], u[ok]].astype(float)
    footprint_mm = cap.true_centres_cam[ok, 2] / rig.config.fx
    err = np.linalg.norm(lifted - cap.true_centres_cam[ok], axis=1)
    assert np.all(err < 0.75 * footprint_mm * 1.05)


def test_board_moves_opposite_to_the_robot():
    rig = SimRig(RigConfig(**NOISE_FREE), 0)
    p0 = rig.config.p0_tcp
    a, b = rig.capture(p0), rig.capture(p0 + [40.0, 0.0, 0.0])
    R = rig.cam2tool[:3, :3]
    shift_cam = (b.true_centres_cam - a.true_centres_cam).mean(axis=0)
    np.testing.assert_allclose(shift_cam, -R.T @ [40.0, 0.0, 0.0], atol=1e-9)
    # camera x ≈ base X, so the image of the board moves left (u decreases) by ~40 mm·f/z
    du = (detect(b.image) - detect(a.image))[:, 0].mean()
    assert -140 < du < -110
    # and the cloud says the same at the detected pixels (nearest lookup)
    ua, va = np.rint(a.true_centres_px).astype(int).T
    ub, vb = np.rint(b.true_centres_px).astype(int).T
    d = b.cloud[vb, ub].astype(float) - a.cloud[va, ua].astype(float)
    np.testing.assert_allclose(d.mean(axis=0), -R.T @ [40.0, 0.0, 0.0], atol=0.1)


# ------------------------------------------------------------------ images are detection-ready


def test_find_circles_grid_on_default_stations():
    session, truth = simulate_session(2, verification=False)
    for station, st_ in zip(session.stations, truth["stations"], strict=True):
        centres = detect(station.image)
        assert centres is not None, f"no grid at station {station.name}"
        err = match_error_px(centres, np.array(st_["true_centres_px"]))
        assert err < 0.3, f"station {station.name}: {err:.3f} px"


def test_light_on_dark_board_is_inverted():
    cfg = RigConfig(
        board=Board(cols=4, rows=11, spacing_mm=12.0, diameter_mm=9.0, polarity="light_on_dark")
    )
    rig = SimRig(cfg, 0)
    cap = rig.capture(cfg.p0_tcp)
    u, v = np.rint(cap.true_centres_px[0]).astype(int)
    assert cap.image[v, u] > 150  # light circle
    assert detect(cap.image) is None
    centres = detect(255 - cap.image)
    assert centres is not None and match_error_px(centres, cap.true_centres_px) < 0.3


# ------------------------------------------------------------------ noise figures


@pytest.mark.parametrize("depth, xy", [(0.005, 0.0), (0.05, 0.02)])
def test_depth_noise_is_along_the_ray_with_the_configured_sigma(depth, xy):
    rig = SimRig(RigConfig(depth_noise_mm=depth, xy_noise_mm=xy), 4)
    cap = rig.capture(rig.config.p0_tcp)
    b2c = board2cam(rig, cap.tcp_actual)
    n, o = b2c[:3, 2], b2c[:3, 3]
    pts = cap.cloud.reshape(-1, 3).astype(float)
    pts = pts[np.abs((pts - o) @ n) < 1.0]  # board points
    if xy == 0:
        r = np.linalg.norm(pts, axis=1)
        t_true = (n @ o) / (pts @ n / r)  # range of the true plane along the same direction
        err = r - t_true
        assert abs(err.mean()) < 0.1 * depth
        assert err.std() == pytest.approx(depth, rel=0.1)
    else:
        # off the plane: depth noise projects by cos(ray, normal) ≈ 1; xy noise by |n_xy|
        along_n = (pts - o) @ n
        expected = np.hypot(depth * abs(n[2]), xy * np.hypot(n[0], n[1]))
        assert along_n.std() == pytest.approx(expected, rel=0.1)


def test_hole_fraction_and_blob_shape():
    rig = SimRig(RigConfig(hole_fraction=0.05), 9)
    cap = rig.capture(rig.config.p0_tcp)
    holes = np.isnan(cap.cloud[..., 0])
    on_board = np.abs(board_plane_distance(rig, cap)) < 1.0
    fraction = holes.sum() / (holes.sum() + on_board.sum())
    assert fraction == pytest.approx(0.05, abs=0.005)
    n_blobs, _ = cv2.connectedComponents(holes.astype(np.uint8))
    assert holes.sum() / (n_blobs - 1) > 50  # blobs, not salt-and-pepper
    assert not np.isnan(SimRig(RigConfig(), 9).capture(rig.config.p0_tcp).cloud).any()


def test_robot_repeatability_sigma():
    # a tiny sensor keeps 300 captures fast; the TCP noise does not depend on the image size
    rig = SimRig(RigConfig(width=64, height=48, robot_repeatability_mm=0.01), 1)
    cmd = rig.config.p0_tcp
    errs = np.array([rig.capture(cmd).tcp_actual for _ in range(300)]) - cmd
    np.testing.assert_allclose(errs.std(axis=0), 0.01, rtol=0.15)
    assert np.abs(errs.mean(axis=0)).max() < 0.003


# ------------------------------------------------------------------ touches and gantry errors


def test_gross_touch_error_appears_in_the_touch():
    base = dict(touch_noise_mm=0.02)
    clean = SimRig(RigConfig(**base), 5)
    gross = SimRig(RigConfig(**base, gross_touch_errors={"d": (0.0, 1.0, 0.0)}), 5)
    for corner in "ABCD":
        diff = gross.touch(corner=corner) - clean.touch(corner=corner)
        expected = [0.0, 1.0, 0.0] if corner == "D" else [0.0, 0.0, 0.0]
        np.testing.assert_allclose(diff, expected, atol=1e-12)
    # a touch by (row, col) on the corner circle gets the same gross error
    rc = gross.board.corner_row_col("D")
    assert np.linalg.norm(gross.touch(circle=rc) - gross.true_corner_base("D")) > 0.8


def test_touch_requires_exactly_one_target():
    rig = SimRig(RigConfig(), 0)
    with pytest.raises(InvalidInputError, match="exactly one"):
        rig.touch()
    with pytest.raises(InvalidInputError, match="exactly one"):
        rig.touch(corner="A", circle=(0, 0))
    with pytest.raises(InvalidInputError, match="unknown corner"):
        rig.touch(corner="E")
    with pytest.raises(InvalidInputError, match="not on a"):
        rig.touch(circle=(11, 0))


def test_squareness_and_axis_scale_change_the_actual_tcp():
    cfg = RigConfig(squareness_deg=0.05, axis_scale_ppm=(100.0, -50.0, 20.0), **NOISE_FREE)
    rig = SimRig(cfg, 0)
    th = np.radians(0.05)
    A = rig.axis_matrix
    np.testing.assert_allclose(A[:, 0], [1 + 100e-6, 0, 0], atol=1e-15)
    np.testing.assert_allclose(
        A[:, 1], (1 - 50e-6) * np.array([np.sin(th), np.cos(th), 0]), atol=1e-15
    )
    np.testing.assert_allclose(A[:, 2], [0, 0, 1 + 20e-6], atol=1e-15)
    p0 = cfg.p0_tcp
    a, b = rig.capture(p0), rig.capture(p0 + [0.0, 40.0, 0.0])
    np.testing.assert_allclose(a.tcp_actual, A @ p0, atol=1e-12)
    move = b.tcp_actual - a.tcp_actual
    np.testing.assert_allclose(
        move, 40 * (1 - 50e-6) * np.array([np.sin(th), np.cos(th), 0]), atol=1e-12
    )
    assert move[0] == pytest.approx(0.0349, abs=1e-4)  # 40 mm · tan 0.05° toward +X
    np.testing.assert_array_equal(b.tcp_reported, p0 + [0.0, 40.0, 0.0])
    # touches report controller coordinates: A⁻¹ · true point
    np.testing.assert_allclose(A @ rig.touch(corner="C"), rig.true_corner_base("C"), atol=1e-9)
    # tcp_centred accounts for A: the board centre is on the optical axis
    cap = rig.capture(rig.tcp_centred())
    cx, cy = cfg.principal_point
    mid = cap.true_centres_px.mean(axis=0)
    assert abs(mid[0] - cx) < 2 and abs(mid[1] - cy) < 2


def test_sensor_scale_scales_the_cloud():
    plain = SimRig(RigConfig(**NOISE_FREE), 0)
    scaled = SimRig(RigConfig(sensor_scale_ppm=1000.0, **NOISE_FREE), 0)
    a, b = plain.capture(plain.config.p0_tcp), scaled.capture(plain.config.p0_tcp)
    np.testing.assert_allclose(b.cloud, a.cloud * 1.001, rtol=1e-6)
    np.testing.assert_allclose(b.true_centres_cam, a.true_centres_cam * 1.001, rtol=1e-12)
    np.testing.assert_array_equal(b.image, a.image)  # the image does not see the scale


# ------------------------------------------------------------------ visibility, poses


def test_visibility_flags_when_the_board_leaves_the_view():
    rig = SimRig(RigConfig(), 0)
    p0 = rig.config.p0_tcp
    assert rig.capture(p0).visible.all()
    partly = rig.capture(p0 + [110.0, 0.0, 0.0])
    assert 0 < partly.visible.sum() < 44
    # the robot moved +X, so the board moved toward −u and leaves the view on the left
    assert np.all(partly.true_centres_px[~partly.visible, 0] < 20)
    far = rig.capture(p0 + [1000.0, 0.0, 0.0])
    assert not far.visible.any()
    assert detect(far.image) is None


def test_random_board_pose_stays_in_view_and_moves():
    rig = SimRig(RigConfig(), 21)
    for _ in range(5):
        pose = rig.random_board_pose()
        step = np.linalg.norm(pose[:2, 3] - rig.board2base[:2, 3])
        tilt_deg = np.degrees(np.arccos(pose[2, 2]))
        assert tilt_deg <= 2.0 + 1e-9
        assert step > 10
        rig.move_board(pose)
        cap = rig.capture(rig.tcp_centred())
        assert cap.visible.all()
    # many moves keep the heading within ±15° of the start pose
    yaw0 = np.degrees(np.arctan2(rig.config.board2base[1, 0], rig.config.board2base[0, 0]))
    for _ in range(50):
        rig.move_board(rig.random_board_pose())
        yaw = np.degrees(np.arctan2(rig.board2base[1, 0], rig.board2base[0, 0]))
        assert abs(yaw - yaw0) <= 15.0 + 1e-9


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"squareness_deg": 0.2, "axis_scale_ppm": (300.0, -200.0, 100.0)},
        {"board": Board(cols=5, rows=9, spacing_mm=10.0, diameter_mm=6.0)},
    ],
)
def test_default_board_is_centred_in_view_at_p0(kwargs):
    rig = SimRig(RigConfig(**kwargs), 0)
    np.testing.assert_allclose(rig.tcp_centred(), rig.config.p0_tcp, atol=1e-9)
    assert rig.working_distance_mm == pytest.approx(470.0)
    cap = rig.capture(rig.config.p0_tcp)
    assert cap.visible.all()
    ok, _ = cv2.findCirclesGrid(
        cap.image, rig.board.pattern_size, flags=cv2.CALIB_CB_ASYMMETRIC_GRID
    )
    assert ok


# ------------------------------------------------------------------ config


def test_config_round_trip_through_json():
    cfg = RigConfig(
        k1=-0.05,
        gross_touch_errors={"D": (0, 1.0, 0)},
        axis_scale_ppm=(1, 2, 3),
        squareness_deg=0.01,
        cx=360.0,
    )
    back = RigConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    assert back.gross_touch_errors == {"D": (0.0, 1.0, 0.0)}
    assert RigConfig.from_dict({"width": 640}).width == 640


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"width": 0}, "width must be an integer"),
        ({"height": 12.5}, "height must be an integer"),
        ({"fx": -3.0}, r"fx must be in"),
        ({"depth_noise_mm": -0.001}, r"depth_noise_mm must be in \[0"),
        ({"xy_noise_mm": float("nan")}, "xy_noise_mm must be finite"),
        ({"image_noise": -1}, "image_noise must be in"),
        ({"blur_px": "0.6"}, "blur_px must be a number"),
        ({"hole_fraction": 0.95}, "hole_fraction must be in"),
        ({"touch_noise_mm": -1}, "touch_noise_mm must be in"),
        ({"robot_repeatability_mm": -1}, "robot_repeatability_mm must be in"),
        ({"background_z_mm": 0}, "background_z_mm must be in"),
        ({"squareness_deg": 45}, "squareness_deg must be in"),
        ({"axis_scale_ppm": (1, 2)}, "axis_scale_ppm must be three numbers"),
        ({"gross_touch_errors": {"E": (0, 1, 0)}}, "unknown corner"),
        ({"gross_touch_errors": {"A": (0, 1)}}, "gross_touch_errors"),
        ({"cam2tool": np.eye(3)}, "cam2tool must be 4×4"),
        ({"board2base": np.diag([1, 1, -1, 1])}, "board2base rotation is not a proper rotation"),
        ({"p0_tcp": [1, 2]}, "p0_tcp must be three"),
        ({"board": {"cols": 4}}, "board must be a Board"),
    ],
)
def test_config_validation(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        RigConfig(**kwargs)


def test_config_from_dict_rejects_unknown_fields_and_bad_distortion():
    with pytest.raises(InvalidInputError, match="unknown rig config field"):
        RigConfig.from_dict({"widht": 100})
    with pytest.raises(InvalidInputError, match="not invertible"):
        SimRig(RigConfig(k1=-3.0), 0)
    with pytest.raises(InvalidInputError, match="seed must be an integer"):
        SimRig(RigConfig(), 1.5)
