"""Detector bias under uneven light, tilt and lens distortion (issue 10, part 2).

Ground truth: the simulator's ``true_centres_px``, the image of each 3D circle centre through
the rendering camera's lens (what ``detect_grid`` is meant to return, not the ellipse centroid).
Renders are clean (no image, depth or robot noise): what is left is bias. Tolerances: the brief's
targets (mean |e| and per-capture shift < 0.005 px, radial scale and apparent sensor scale within
±5 ppm, a true +300 ppm sensor within ±10 ppm); the detector before the flat-field read +71 ppm,
before the distortion-aware centroid correction −24 ppm with k1 = −0.1.
"""

from __future__ import annotations

import numpy as np
import pytest

from calib_core.board import Board
from calib_core.detect import (
    _apply_h,
    _board_to_image_map,
    _centroid_bias,
    _illumination_fit,
    detect_grid,
)
from calib_core.lift import lift_centres
from calib_core.simulate import RigConfig, SimRig, centred_board2base
from calib_core.solve import StationObservation
from calib_core.systematics import estimate_systematics

CLEAN = dict(image_noise=0.0, depth_noise_mm=0.0, robot_repeatability_mm=0.0,
             touch_noise_mm=0.0, blur_px=0.7)
VIG = dict(vignetting=0.25, illumination_gradient=0.05)
MOVES = ((-10.0, 0.0, 0.0), (10.0, 0.0, 0.0), (0.0, 10.0, 0.0))


def tilted(fields: dict, tilt_deg: float, phi_deg: float, **extra) -> RigConfig:
    cfg = RigConfig(**CLEAN, **fields, **extra)
    cam_origin = cfg.axis_matrix() @ cfg.p0_tcp + cfg.cam2tool[:3, 3]
    phi = np.radians(phi_deg)
    b2b = centred_board2base(cfg.board, cfg.cam2tool, cam_origin,
                             (tilt_deg * np.cos(phi), tilt_deg * np.sin(phi)))
    return RigConfig(**CLEAN, **fields, **extra, board2base=b2b)


def run(cfg: RigConfig, n: int, seed: int = 0):
    """Per-capture errors (px), positions from the principal point and the sensor scale."""
    rig = SimRig(cfg, seed)
    pp = np.array(cfg.principal_point)
    errs, rel, obs = [], [], []
    for k in range(n):
        tcp = cfg.p0_tcp + MOVES[k % 3]
        cap = rig.capture(tcp)
        det = detect_grid(cap.image, cfg.board)
        assert det.found, det.reason
        errs.append(det.centres_px - cap.true_centres_px)
        rel.append(cap.true_centres_px - pp)
        pts = lift_centres(cap.cloud, det.centres_px, method="plane").points
        obs.append(StationObservation(f"S{k}", tcp, pts))
    e, r = np.concatenate(errs), np.concatenate(rel)
    radial_ppm = float(np.sum(e * r) / np.sum(r * r) * 1e6)
    scale = estimate_systematics(obs, cfg.board).sensor_scale_ppm
    return errs, radial_ppm, scale


@pytest.mark.parametrize(("tilt", "phi"), [(5.0, 30.0), (20.0, 200.0), (35.0, 110.0)])
def test_vignetting_and_gradient_move_no_centre(tilt, phi):
    errs, radial_ppm, scale = run(tilted(VIG, tilt, phi), 2)
    for e in errs:
        assert np.hypot(*e.T).mean() < 0.005
        assert np.hypot(*e.mean(axis=0)) < 0.005
        assert np.hypot(*e.T).max() < 0.02
    assert abs(radial_ppm) < 5.0
    assert abs(scale) < 5.0


def test_a_true_sensor_scale_reads_true():
    _, _, scale = run(tilted(VIG, 10.0, 300.0, sensor_scale_ppm=300.0), 3)
    assert scale == pytest.approx(300.0, abs=10.0)


def test_light_circles_on_a_dark_board_under_vignetting():
    board = Board(cols=4, rows=11, spacing_mm=12.0, diameter_mm=9.0, polarity="light_on_dark")
    cfg = tilted({**VIG, "illumination_gradient": -0.05}, 15.0, 45.0, board=board)
    errs, radial_ppm, _ = run(cfg, 1)
    # the background is the dark print (40 grey levels): its uint8 steps are 5× larger relative
    # to the flat field than on paper, so noise-free renders scatter more (not a shift)
    assert np.hypot(*errs[0].T).mean() < 0.01
    assert np.hypot(*errs[0].mean(axis=0)) < 0.005
    assert abs(radial_ppm) < 5.0


def test_lens_distortion_the_detector_is_not_told():
    errs, radial_ppm, scale = run(tilted(VIG, 10.0, 80.0, k1=-0.1, k2=0.02), 2)
    assert np.hypot(*errs[0].T).mean() < 0.005
    assert abs(radial_ppm) < 5.0 and abs(scale) < 5.0


# ----------------------------------------------------------------------------- the pieces


def test_illumination_fit_recovers_light_and_print_ratio_and_ignores_a_speck():
    rng = np.random.default_rng(1)
    x, y = (rng.uniform(-1, 1, (3, 600)) for _ in range(2))
    light = np.exp(0.05 * x - 0.03 * y + 0.02 * x * x - 0.015 * x * y + 0.01 * y * y)
    inner = np.hypot(x, y) < 0.3
    ring = np.hypot(x, y) > 0.7
    ratio = np.array([0.2, 5.0, 0.2])[:, None]  # dark, light, dark circles
    truth = 180.0 * light
    vals = truth * np.where(inner, ratio, 1.0) + rng.normal(0, 0.3, truth.shape)
    vals[0, np.flatnonzero(ring[0])[:25]] = 20.0  # dirt on the ring of circle 0
    ring[2, :] = False  # no ring: no fit
    bg, f, sigma, ok = _illumination_fit(vals, x, y, ring, inner)
    assert ok.tolist() == [True, True, False]
    np.testing.assert_allclose(bg[:2], truth[:2], rtol=2e-3)  # the dirt would cost ~10 %
    np.testing.assert_allclose(f[:2], [0.2, 5.0], rtol=2e-3)
    assert sigma[:2] == pytest.approx([0.3, 0.3], rel=0.5)


def conic_centre_bias(hm: np.ndarray, model: np.ndarray, radius_mm: float) -> np.ndarray:
    """Exact ellipse centre minus projected centre of circles under a homography (conics)."""
    hinv = np.linalg.inv(hm)
    out = np.empty((len(model), 2))
    for i, (cx, cy) in enumerate(model):
        c = np.array([[1.0, 0, -cx], [0, 1.0, -cy], [-cx, -cy, cx * cx + cy * cy - radius_mm**2]])
        m = hinv.T @ c @ hinv
        out[i] = np.linalg.solve(m[:2, :2], -m[:2, 2])
    return out - _apply_h(hm, model)


def test_centroid_bias_quadrature_matches_the_conic_centre():
    board = Board(cols=4, rows=11, spacing_mm=12.0, diameter_mm=9.0)
    model = board.points_mm()[:, :2]
    th = np.radians(40.0)  # a strongly tilted view
    hm = np.array([[2.5, 0.3, 200.0], [-0.2, 2.5 * np.cos(th), 150.0], [0.0, 0.004, 1.0]])
    exact = conic_centre_bias(hm, model, 4.5)
    assert np.abs(exact).max() > 0.05  # a real effect at this tilt
    # the residual polynomial of an exact homography is zero: the map is the homography
    f = _board_to_image_map(hm, model, _apply_h(hm, model))
    np.testing.assert_allclose(_centroid_bias(f, model, 4.5), exact, atol=1e-6)


@pytest.mark.parametrize("seed", [1, 3])
def test_a_specular_spot_moves_no_centre(seed, monkeypatch):
    """Light *added* to print and paper (the `real` rig's specular spot) is modelled per circle.

    Clean `real` captures (no image or depth noise) whose spot lies on the grid: with the
    additive-light model every centre is within 0.04 px of the truth (mean < 0.012 px); the
    multiplicative flat-field alone left 0.10–0.16 px on the circles under the spot.
    """
    from calib_core import detect
    from calib_core.simulate import rig_config

    cfg = rig_config("real", seed=seed, image_noise=0.0, depth_noise_mm=0.0)
    cap = SimRig(cfg, seed).capture(cfg.p0_tcp)

    def err():
        det = detect_grid(cap.image, cfg.board)
        assert det.found, det.reason
        return np.linalg.norm(det.centres_px - cap.true_centres_px, axis=1)

    e = err()
    assert e.max() < 0.04 and e.mean() < 0.012, (e.max(), e.mean())
    monkeypatch.setattr(detect, "_ADDED_LIGHT_LOG_RATIO", np.inf)  # the spot not modelled
    assert err().max() > 0.08
