"""Tests of calib_core.detect: labelling, sub-pixel accuracy, inputs, failures, real photos.

Synthetic images come from a small renderer below: circles are area-sampled (supersampled) under
a pinhole homography board mm → image px, so the true centres are known analytically: the
projections ``H · (x, y, 1)`` of the board's circle centres (not the ellipse centres).
Pixel convention as OpenCV: the centre of ``img[v, u]`` is at the integer (u, v).
"""

from __future__ import annotations

import json
import time

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.board import Board
from calib_core.detect import Detection, _jacobian, detect_grid, rotated_180_order
from calib_core.errors import InvalidInputError
from calib_core.simulate import RigConfig, SimRig

SIZE = (728, 544)  # (W, H) px
BOARD = Board(cols=4, rows=11, spacing_mm=12.0, diameter_mm=9.0)


# ----------------------------------------------------------------------------- renderer


def camera_homography(
    board: Board,
    *,
    roll_deg: float = 0.0,
    tilt_deg: float = 0.0,
    tilt_axis_deg: float = 0.0,
    px_per_mm: float = 2.5,
    offset_px: tuple[float, float] = (0.0, 0.0),
    front: bool = True,
    f_px: float = 1000.0,
    size: tuple[int, int] = SIZE,
) -> np.ndarray:
    """Homography board mm (x, y) → image px (u, v) of a pinhole camera looking at the board.

    ``front=True``: the camera sees the printed face, board z (out of the face) points at the
    camera, as board.py defines it. ``front=False`` is the mirror image (seen from behind).
    ``roll_deg`` turns the board in its plane, ``tilt_deg`` tilts it about an in-image axis.
    """
    w, h = size
    k = np.array([[f_px, 0, (w - 1) / 2], [0, f_px, (h - 1) / 2], [0, 0, 1.0]])
    th = np.radians(roll_deg)
    rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    r0 = np.diag([1.0, -1.0, -1.0]) if front else np.eye(3)  # board z → -z_cam (towards camera)
    a, ax = np.radians(tilt_deg), np.radians(tilt_axis_deg)
    axis = np.array([np.cos(ax), np.sin(ax), 0.0])
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rt = np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx
    board2cam_rot = rt @ r0 @ rz
    centre = np.append(board.points_mm()[:, :2].mean(axis=0), 0.0)
    z = f_px / px_per_mm
    t = np.array([offset_px[0] / px_per_mm, offset_px[1] / px_per_mm, z]) - board2cam_rot @ centre
    hm = k @ np.column_stack([board2cam_rot[:, 0], board2cam_rot[:, 1], t])
    return hm / hm[2, 2]


def project(hm: np.ndarray, pts_mm: np.ndarray) -> np.ndarray:
    q = np.column_stack([pts_mm[:, :2], np.ones(len(pts_mm))]) @ hm.T
    return q[:, :2] / q[:, 2:3]


def render(
    board: Board,
    hm: np.ndarray,
    *,
    size: tuple[int, int] = SIZE,
    fg: float = 30.0,
    bg: float = 220.0,
    ss: int = 6,
    noise: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """Area-sampled float image (H, W) of the board's circles: ss×ss samples per pixel."""
    w, h = size
    img = np.full((h, w), bg, dtype=float)
    hinv = np.linalg.inv(hm)
    rho = board.diameter_mm / 2
    off = (np.arange(ss) + 0.5) / ss - 0.5
    for c in board.points_mm()[:, :2]:
        # the image of the circle's bounding square contains the image of the circle
        q = project(hm, c + rho * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]))
        u0, u1 = max(int(q[:, 0].min()) - 1, 0), min(int(q[:, 0].max()) + 2, w - 1)
        v0, v1 = max(int(q[:, 1].min()) - 1, 0), min(int(q[:, 1].max()) + 2, h - 1)
        if u1 < u0 or v1 < v0:
            continue
        us = np.arange(u0, u1 + 1)[None, :, None, None] + off[None, None, None, :]
        vs = np.arange(v0, v1 + 1)[:, None, None, None] + off[None, None, :, None]
        us, vs = np.broadcast_arrays(us, vs)
        x = hinv[0, 0] * us + hinv[0, 1] * vs + hinv[0, 2]
        y = hinv[1, 0] * us + hinv[1, 1] * vs + hinv[1, 2]
        s = hinv[2, 0] * us + hinv[2, 1] * vs + hinv[2, 2]
        cover = (((x / s - c[0]) ** 2 + (y / s - c[1]) ** 2) <= rho**2).mean(axis=(2, 3))
        img[v0 : v1 + 1, u0 : u1 + 1] -= (bg - fg) * cover
    if noise:
        img += np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return img


def to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def homography_fit(board: Board, centres: np.ndarray) -> tuple[float, float]:
    """(RMS px, det of d(u,v)/d(x,y) at the board centre) of the board model → centres fit."""
    model = board.points_mm()[:, :2]
    hm, _ = cv2.findHomography(model, centres, 0)
    rms = float(np.sqrt(np.mean(np.sum((project(hm, model) - centres) ** 2, axis=1))))
    det = float(np.linalg.det(_jacobian(hm, model.mean(axis=0, keepdims=True))[0]))
    return rms, det


def max_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.hypot(*(a - b).T)))


# ----------------------------------------------------------------------------- labelling


@pytest.mark.parametrize("roll_deg", [0, 90, 180, 270])
def test_labelling_is_exact_at_every_quarter_turn(roll_deg):
    # 11 rows (odd): the pattern's only symmetry is a mirror, so with the handedness rule the
    # labelling is unique: point 0 is the physical circle A at every rotation, no 180° ambiguity
    hm = camera_homography(BOARD, roll_deg=roll_deg, tilt_deg=10, tilt_axis_deg=20, px_per_mm=2.2)
    truth = project(hm, BOARD.points_mm())
    det = detect_grid(to_u8(render(BOARD, hm)), BOARD)
    assert det.found, det.reason
    assert det.centres_px.shape == (44, 2) and det.centres_px.dtype == np.float64
    assert max_err(det.centres_px, truth) < 0.05
    rms, jdet = homography_fit(BOARD, det.centres_px)
    assert rms < 0.05 and jdet < 0  # sub-pixel fit, right-handed (not mirrored)
    assert det.strategy == "dark/default-blob/default"
    assert det.image_size == SIZE


def test_perspective_subpixel_accuracy():
    # 35° tilt: the projected-circle centroid is ~0.07 px off the projected centre (OpenCV's
    # blob centres show it); refinement + perspective-bias correction must stay below 0.05 px
    hm = camera_homography(BOARD, roll_deg=20, tilt_deg=35, tilt_axis_deg=30, px_per_mm=2.5)
    truth = project(hm, BOARD.points_mm())
    img = render(BOARD, hm, ss=8)
    det = detect_grid(to_u8(img), BOARD)
    assert det.found, det.reason
    err = np.hypot(*(det.centres_px - truth).T)
    assert err.max() < 0.05
    assert np.sqrt(np.mean(err**2)) < 0.02
    ok, raw = cv2.findCirclesGrid(to_u8(img), (4, 11), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
    raw = raw.reshape(-1, 2)
    # the refinement must beat OpenCV's own blob centres (matched by position)
    nearest = np.argmin(np.sum((truth[:, None] - raw[None]) ** 2, axis=2), axis=1)
    assert err.max() < max_err(raw[nearest], truth)
    assert det.diameter_px == pytest.approx(9.0 * 2.5, rel=0.1)


def test_subpixel_accuracy_with_noise():
    hm = camera_homography(BOARD, roll_deg=-15, tilt_deg=25, tilt_axis_deg=70, px_per_mm=2.4)
    truth = project(hm, BOARD.points_mm())
    det = detect_grid(to_u8(render(BOARD, hm, noise=3.0, seed=7)), BOARD)
    assert det.found, det.reason
    assert max_err(det.centres_px, truth) < 0.05


@settings(max_examples=20, deadline=None, derandomize=True)
@given(
    roll=st.floats(0, 360),
    tilt=st.floats(0, 25),
    tilt_axis=st.floats(0, 180),
    scale=st.floats(1.7, 2.5),
    du=st.floats(-40, 40),
    dv=st.floats(-30, 30),
)
def test_labelling_property_any_pose(roll, tilt, tilt_axis, scale, du, dv):
    hm = camera_homography(
        BOARD, roll_deg=roll, tilt_deg=tilt, tilt_axis_deg=tilt_axis, px_per_mm=scale,
        offset_px=(du, dv),
    )
    truth = project(hm, BOARD.points_mm())
    det = detect_grid(to_u8(render(BOARD, hm, ss=4)), BOARD)
    assert det.found, det.reason
    # ss=4 quantises coverage to 1/16: a looser bound than the ss=8 accuracy test
    assert max_err(det.centres_px, truth) < 0.1
    assert homography_fit(BOARD, det.centres_px)[1] < 0


@pytest.mark.parametrize("roll_deg", [0, 90, 180, 270, 30])
def test_even_rows_180_ambiguity_rule(roll_deg):
    # 10 rows (even): the pattern is symmetric under 180°; OpenCV's own order is often wrong
    # here, and of the two valid labellings point 0 is the one nearest the image's top-left
    board = Board(cols=4, rows=10, spacing_mm=12.0, diameter_mm=9.0)
    hm = camera_homography(board, roll_deg=roll_deg, tilt_deg=10, px_per_mm=2.2)
    truth = project(hm, board.points_mm())
    det = detect_grid(to_u8(render(board, hm)), board)
    assert det.found, det.reason
    perm = rotated_180_order(board)
    alternatives = [truth, truth[perm]]
    errs = [max_err(det.centres_px, t) for t in alternatives]
    assert min(errs) < 0.05
    chosen = alternatives[int(np.argmin(errs))]
    other = alternatives[int(np.argmax(errs))]
    assert chosen[0].sum() < other[0].sum()
    assert homography_fit(board, det.centres_px)[1] < 0


def test_rotated_180_order():
    assert rotated_180_order(BOARD) is None  # odd rows: unique labelling
    board = Board(cols=5, rows=8, spacing_mm=10.0, diameter_mm=6.0)
    perm = rotated_180_order(board)
    assert perm[0] == board.count - 1 and perm[board.count - 1] == 0
    np.testing.assert_array_equal(perm[perm], np.arange(board.count))
    p = board.points_mm()
    np.testing.assert_allclose(p[perm], p.max(axis=0) - p)


def test_mirror_image_is_rejected():
    # a 10-row board seen from behind (or printed mirror-inverted) has no right-handed labelling
    board = Board(cols=4, rows=10, spacing_mm=12.0, diameter_mm=9.0)
    hm = camera_homography(board, roll_deg=90, px_per_mm=2.2, front=False)
    det = detect_grid(to_u8(render(board, hm)), board)
    assert not det.found
    assert "mirrored" in det.reason


# ----------------------------------------------------------------------------- inputs


@pytest.fixture(scope="module")
def scene():
    hm = camera_homography(BOARD, roll_deg=12, tilt_deg=15, px_per_mm=2.3)
    img = render(BOARD, hm, noise=1.0, seed=3)
    return img, project(hm, BOARD.points_mm())


def test_sixteen_bit_twelve_bit_data(scene):
    img, truth = scene
    # 12-bit data in a 16-bit container: >> 8 would leave values 0..15
    img16 = np.clip(np.round(img * 16.0), 0, 4095).astype(np.uint16)
    det = detect_grid(img16, BOARD)
    assert det.found, det.reason
    assert max_err(det.centres_px, truth) < 0.05
    assert det.strategy == "dark/default-blob/default"


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_colour_and_single_channel_inputs(scene, channels):
    img, truth = scene
    u8 = to_u8(img)
    if channels == 1:
        image = u8[:, :, None]
    else:
        image = np.repeat(u8[:, :, None], channels, axis=2)
        if channels == 4:
            image[:, :, 3] = 255  # alpha
    det = detect_grid(image, BOARD)
    assert det.found, det.reason
    assert max_err(det.centres_px, truth) < 0.05


def test_sixteen_bit_colour(scene):
    img, truth = scene
    img16 = np.repeat(np.round(img * 200.0).clip(0, 65535).astype(np.uint16)[:, :, None], 3, 2)
    det = detect_grid(img16, BOARD)
    assert det.found and max_err(det.centres_px, truth) < 0.05


def test_light_on_dark_board(scene):
    img, truth = scene
    inverted = 255 - to_u8(img)
    light = Board(cols=4, rows=11, spacing_mm=12.0, diameter_mm=9.0, polarity="light_on_dark")
    det = detect_grid(inverted, light)
    assert det.found and det.strategy == "light/default-blob/default"
    assert max_err(det.centres_px, truth) < 0.05
    # a wrong polarity setting costs one retry, not the detection
    det = detect_grid(inverted, BOARD)
    assert det.found and det.strategy == "light/default-blob/default"
    assert max_err(det.centres_px, truth) < 0.05


def test_dark_low_contrast_image_needs_the_sized_detector(scene):
    img, truth = scene
    dark = to_u8(10.0 + (img - 30.0) * (30.0 / 190.0))  # 10..40: below OpenCV's 50..220 thresholds
    det = detect_grid(dark, BOARD)
    assert det.found, det.reason
    assert det.strategy == "dark/sized-blob/default"
    assert max_err(det.centres_px, truth) < 0.1  # 30 grey levels of contrast
    det = detect_grid(dark, BOARD, expected_diameter_px=20.0)
    assert det.found and det.strategy == "dark/sized-blob/default"


# ----------------------------------------------------------------------------- not found


def test_blank_image_not_found():
    det = detect_grid(np.full((480, 640), 128, np.uint8), BOARD)
    assert isinstance(det, Detection) and not det.found and det.centres_px is None
    assert det.blob_count == 0 and det.blob_diameter_px is None
    assert "no dark or light blobs" in det.reason and "expected 44" in det.reason
    assert "exposure" in det.hint
    assert det.image_size == (640, 480)


def test_board_partly_out_of_view():
    hm = camera_homography(BOARD, px_per_mm=2.2, roll_deg=90, offset_px=(-250, 0))
    det = detect_grid(to_u8(render(BOARD, hm)), BOARD)
    assert not det.found
    assert 10 < det.blob_count < 44
    lo, med, hi = det.blob_diameter_px
    assert lo <= med <= hi and med == pytest.approx(9.0 * 2.2, rel=0.2)
    assert f"saw {det.blob_count} dark blobs" in det.reason
    assert "expected 44" in det.reason and "out of view" in det.reason
    assert "in view" in det.hint


@pytest.mark.parametrize("offset_mm", [150.0, 200.0, 300.0, 400.0])
def test_board_out_of_view_answers_quickly(offset_mm):
    # regression: with the board (partly) out of view the sim image is flat noise; the blob
    # counter's thresholds sat inside the noise band and findCirclesGrid searched ~12 000
    # specks for > 40 s. The bound is generous (0.04–0.1 s measured on a 2-core machine).
    rig = SimRig(RigConfig(), 0)
    cap = rig.capture(rig.config.p0_tcp + np.array([offset_mm, 0.0, 0.0]))
    start = time.perf_counter()
    det = detect_grid(cap.image, rig.board)
    assert time.perf_counter() - start < 3.0
    assert not det.found and det.centres_px is None
    assert det.blob_count < 44 and "expected 44" in det.reason
    assert "in view" in det.hint


def test_flat_noise_image_has_no_blobs():
    noise = np.random.default_rng(3).normal(90.0, 2.0, (544, 728))
    det = detect_grid(np.clip(noise, 0, 255).astype(np.uint8), BOARD)
    assert not det.found and det.blob_count == 0
    assert "saw no dark or light blobs" in det.reason


def test_thousands_of_blobs_are_not_searched():
    # clutter of similar dots: each strategy that would see far more blobs than the grid has
    # is skipped (the grid search grows faster than quadratically) and the reason says so
    rng = np.random.default_rng(0)
    img = np.full((544, 728), 200, np.uint8)
    for u, v in rng.uniform([5, 5], [723, 539], (3000, 2)):
        cv2.circle(img, (int(u), int(v)), 3, 40, -1)
    start = time.perf_counter()
    det = detect_grid(img, BOARD)
    assert time.perf_counter() - start < 3.0
    assert not det.found
    assert "too many to search for the grid (limit 500)" in det.reason


def test_wrong_board_size_setting():
    hm = camera_homography(BOARD, px_per_mm=2.2, roll_deg=90)
    image = to_u8(render(BOARD, hm))
    det = detect_grid(image, Board(cols=4, rows=9, spacing_mm=12.0, diameter_mm=9.0))
    assert not det.found
    assert det.blob_count == 44
    assert "expected 36" in det.reason and "4×9 grid" in det.reason
    assert "board size" in det.hint


def test_to_dict_is_json(scene):
    img, _ = scene
    found = detect_grid(to_u8(img), BOARD).to_dict()
    missing = detect_grid(np.zeros((100, 100), np.uint8), BOARD).to_dict()
    for d in (found, missing):
        assert json.loads(json.dumps(d)) == d
    assert len(found["centres_px"]) == 44 and found["found"] is True
    assert isinstance(found["rms_px"], float) and len(found["blob_diameter_px"]) == 3
    assert missing["centres_px"] is None and missing["found"] is False


# ----------------------------------------------------------------------------- invalid input


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((50, 60), np.float32), "dtype float32"),
        (np.zeros((50, 60), bool), "dtype bool"),
        (np.zeros(100, np.uint8), r"shape \(100,\)"),
        (np.zeros((50, 60, 2), np.uint8), r"shape \(50, 60, 2\)"),
        (np.zeros((2, 50, 60, 3), np.uint8), r"shape \(2, 50, 60, 3\)"),
        (np.zeros((0, 60), np.uint8), "empty"),
        (np.zeros((4, 60), np.uint8), "too small"),
    ],
)
def test_invalid_images_raise(image, match):
    with pytest.raises(InvalidInputError, match=match):
        detect_grid(image, BOARD)


@pytest.mark.parametrize("value", [0.0, -3.0, float("nan"), "20"])
def test_invalid_expected_diameter_raises(value):
    with pytest.raises(InvalidInputError, match="expected_diameter_px"):
        detect_grid(np.zeros((50, 60), np.uint8), BOARD, expected_diameter_px=value)


def test_board_must_be_a_board():
    with pytest.raises(InvalidInputError, match="must be a calib_core.board.Board"):
        detect_grid(np.zeros((50, 60), np.uint8), {"cols": 4, "rows": 11})


# ----------------------------------------------------------------------------- real photos

CLOUDCV = [f"cloudcv_acircles_4x11/grid_{i:02d}.png" for i in range(1, 11)]
XEMA_E2H = [f"open3dv_xema_handeye/eye_to_hand/pos{i}.png" for i in range(5)]
XEMA_EIH = [f"open3dv_xema_handeye/eye_in_hand/pos{i}.png" for i in range(8)]
# 7×11 white circles on black; the diameters are not published: any value the board accepts
E2H_BOARD = Board(cols=7, rows=11, spacing_mm=20.0, diameter_mm=12.0, polarity="light_on_dark")
EIH_BOARD = Board(cols=7, rows=11, spacing_mm=10.0, diameter_mm=6.0, polarity="light_on_dark")
CLOUDCV_BOARD = Board(cols=4, rows=11, spacing_mm=10.0, diameter_mm=6.0)  # spacing unverified


def _read(real_data, rel):
    image = cv2.imread(str(real_data / rel), cv2.IMREAD_UNCHANGED)
    assert image is not None, rel
    return image


def _pnp_rms(real_data, folder, board, centres):
    values = np.loadtxt(real_data / folder / "param.txt").ravel()
    k, dist = values[:9].reshape(3, 3), values[9:14]
    obj = board.points_mm()
    ok, rvec, tvec = cv2.solvePnP(obj, centres, k, dist)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - centres) ** 2, axis=1))))


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("rel", "board", "max_rms"),
    # the webcam photos have uncorrected lens distortion that a homography cannot absorb
    # (OpenCV's own centres give 0.11–0.55 px): 0.6 px for them, 0.15 px for the Xema camera
    [(r, CLOUDCV_BOARD, 0.6) for r in CLOUDCV]
    + [(r, E2H_BOARD, 0.15) for r in XEMA_E2H]
    + [(r, EIH_BOARD, 0.15) for r in XEMA_EIH]
    + [("open3dv_xema_handeye/derived/e2h_pos0_board_roi.png", E2H_BOARD, 0.15)],
)
def test_real_photos_found(real_data, rel, board, max_rms):
    det = detect_grid(_read(real_data, rel), board)
    assert det.found, det.reason
    rms, jdet = homography_fit(board, det.centres_px)
    assert det.rms_px == pytest.approx(rms, abs=1e-6)
    assert rms < max_rms
    assert jdet < 0  # right-handed: the same rule on every photo


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("folder", "board", "max_rms"),
    [("open3dv_xema_handeye/eye_to_hand", E2H_BOARD, 0.1),
     ("open3dv_xema_handeye/eye_in_hand", EIH_BOARD, 0.05)],
)  # fmt: skip
def test_real_photos_reproject_with_intrinsics(real_data, folder, board, max_rms):
    # with the published intrinsics a PnP fit of the refined centres reprojects to a few
    # hundredths of a pixel (README: 0.065–0.092 and 0.023–0.042 px with OpenCV's centres)
    for path in sorted((real_data / folder).glob("pos*.png")):
        det = detect_grid(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), board)
        assert det.found, (path.name, det.reason)
        assert _pnp_rms(real_data, folder, board, det.centres_px) < max_rms, path.name


@pytest.mark.realdata
def test_real_roi_matches_full_image(real_data):
    full = detect_grid(_read(real_data, XEMA_E2H[0]), E2H_BOARD)
    roi = detect_grid(_read(real_data, "open3dv_xema_handeye/derived/e2h_pos0_board_roi.png"),
                      E2H_BOARD)  # fmt: skip
    assert full.found and roi.found
    # crop origin u0 = 206, v0 = 145 (README); same labelling, same centres
    assert max_err(roi.centres_px + [206, 145], full.centres_px) < 0.02


@pytest.mark.realdata
def test_real_7x13_found_only_with_its_size(real_data):
    image = _read(real_data, "cloudcv_acircles_4x11/acircles1_7x13.png")
    det = detect_grid(image, Board(cols=7, rows=13, spacing_mm=10.0, diameter_mm=6.0))
    assert det.found, det.reason
    assert homography_fit(Board(cols=7, rows=13), det.centres_px)[0] < 0.6
    det = detect_grid(image, CLOUDCV_BOARD)
    assert not det.found and det.centres_px is None
    assert "expected 44" in det.reason and det.blob_count > 0
    assert "board size" in det.hint
