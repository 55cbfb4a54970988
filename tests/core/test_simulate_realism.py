"""The harsher simulator (``realism="real"``): each effect measured on renders, no truth leaks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calib_core.errors import InvalidInputError
from calib_core.simulate import (
    DEFAULT_WORKING_DISTANCE_MM,
    INK_GRAY,
    PAPER_GRAY,
    TABLE_GRAY,
    RigConfig,
    SimRig,
    rig_config,
    simulate_session,
)
from calib_core.solve import NoiseModel
from cli.main import main as cli_main

QUIET = dict(image_noise=0.0, depth_noise_mm=0.0, robot_repeatability_mm=0.0, touch_noise_mm=0.0)
NOISE_KEYS = ("robot_repeatability_mm", "touch_sigma_mm", "touch_noise_mm", "depth_noise_mm",
              "noise", "realism", "vignetting")


def test_ideal_is_todays_default():
    assert rig_config("ideal") == RigConfig()
    cfg = rig_config("ideal", noise=2.0, hole_fraction=0.1)
    assert cfg.robot_repeatability_mm == pytest.approx(0.02)
    assert cfg.touch_noise_mm == pytest.approx(0.04) and cfg.hole_fraction == 0.1


@pytest.mark.parametrize("seed", range(6))
def test_real_draws_meet_the_brief(seed):
    cfg = rig_config("real", seed=seed)
    assert cfg.realism == "real"
    assert cfg.vignetting >= 0.25 and abs(cfg.illumination_gradient) >= 0.05
    assert cfg.k1 < 0 and cfg.blur_px >= 0.7 and cfg.supersample >= 4
    prior = NoiseModel()
    assert cfg.robot_repeatability_mm != prior.robot_mm
    assert cfg.touch_noise_mm != prior.touch_mm
    tilt = np.degrees(np.arccos(cfg.board2base[2, 2]))  # board normal vs base Z
    assert 2.0 - 1e-9 <= tilt <= 10.0 + 1e-9
    assert rig_config("real", seed=seed) == cfg  # deterministic
    assert rig_config("real", seed=seed + 100) != cfg


def test_bad_realism_and_fields():
    with pytest.raises(InvalidInputError,
                       match=r"unknown realism 'harsh' \(use one of 'ideal', 'real'\)"):
        rig_config("harsh")
    with pytest.raises(InvalidInputError, match="unknown realism 'nope'"):
        RigConfig(realism="nope")
    with pytest.raises(InvalidInputError, match="supersample must be an integer"):
        RigConfig(supersample=0)
    with pytest.raises(InvalidInputError, match="vignetting must be in"):
        RigConfig(vignetting=1.5)
    with pytest.raises(InvalidInputError, match="unknown depth_noise_growth 'cubic'"):
        RigConfig(depth_noise_growth="cubic")
    cfg = rig_config("real", seed=1)
    assert RigConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def _off_board(**kw) -> RigConfig:
    """A rig whose board is far out of view: the image is the table only."""
    b2b = RigConfig().board2base.copy()
    b2b[:3, 3] += [5000.0, 0.0, 0.0]
    return RigConfig(board2base=b2b, blur_px=0.0, **QUIET, **kw)


def test_vignetting_and_gradient_on_a_flat_scene():
    cfg = _off_board(vignetting=0.3, illumination_gradient=0.06)
    img = SimRig(cfg, 0).capture(cfg.p0_tcp).image.astype(float)
    h, w = img.shape
    tl, tr, bl, br = img[0, 0], img[0, -1], img[-1, 0], img[-1, -1]
    # corners lose 30 %, times 1 ± half the gradient: the right side is 6 % brighter
    assert np.mean([tl, tr, bl, br]) == pytest.approx(0.7 * TABLE_GRAY, abs=1.0)
    assert tr / tl == pytest.approx(1.03 / 0.97, abs=0.01)
    centre = img[h // 2 - 2 : h // 2 + 2, w // 2 - 2 : w // 2 + 2].mean()
    assert centre == pytest.approx(TABLE_GRAY, abs=1.0)
    mid_l, mid_r = img[h // 2, 0], img[h // 2, -1]
    assert mid_r - mid_l > 0.03 * TABLE_GRAY


def test_depth_noise_grows_with_range_squared():
    # flat table only; noise along the ray measured at two heights of the camera
    cfg = _off_board(depth_noise_growth="quadratic")
    cfg = RigConfig.from_dict({**cfg.to_dict(), "depth_noise_mm": 0.01})
    rig = SimRig(cfg, 3)
    stds, zs = [], []
    for dz in (0.0, 400.0):
        cap = rig.capture(cfg.p0_tcp + [0.0, 0.0, dz])
        z = cap.cloud[200:340, 250:480, 2].astype(float)
        z = z[np.isfinite(z)]
        zs.append(float(np.median(z)))
        stds.append(float(np.std(np.diff(cap.cloud[200:340, 250:480, 2], axis=1))) / np.sqrt(2))
    expected = (zs[1] / zs[0]) ** 2
    assert stds[1] / stds[0] == pytest.approx(expected, rel=0.1)
    assert stds[0] == pytest.approx(0.01 * (zs[0] / DEFAULT_WORKING_DISTANCE_MM) ** 2, rel=0.15)


def test_depth_field_is_smooth_and_fixed_to_the_sensor():
    cfg = _off_board(depth_field_mm=0.02, depth_field_px=60.0)
    rig = SimRig(cfg, 4)
    flat = SimRig(_off_board(), 4)
    a = rig.capture(cfg.p0_tcp).cloud[..., 2] - flat.capture(cfg.p0_tcp).cloud[..., 2]
    b = rig.capture(cfg.p0_tcp).cloud[..., 2] - flat.capture(cfg.p0_tcp).cloud[..., 2]
    np.testing.assert_allclose(a, b, atol=1e-4)  # same error at every capture
    rms = float(np.sqrt(np.nanmean(a.astype(float) ** 2)))
    assert 0.01 < rms < 0.04
    # smooth: neighbouring pixels differ by far less than the field itself
    assert float(np.nanstd(np.diff(a, axis=1))) < 0.05 * rms


def test_holes_cling_to_the_dark_circles():
    cfg = RigConfig(dark_hole_fraction=0.3, blur_px=0.0, **QUIET)
    cap = SimRig(cfg, 5).capture(cfg.p0_tcp)
    lost = ~np.isfinite(cap.cloud[..., 2])
    ink = np.abs(cap.image.astype(float) - INK_GRAY) < 5
    paper = np.abs(cap.image.astype(float) - PAPER_GRAY) < 5
    assert 0.2 < lost[ink].mean() < 0.4
    assert lost[paper].mean() < 0.01


def test_specular_spot_brightens_and_blinds():
    cfg = RigConfig(specular_gray=60.0, specular_sigma_px=20.0, blur_px=0.0, **QUIET)
    cap = SimRig(cfg, 6).capture(cfg.p0_tcp)
    base = SimRig(RigConfig(blur_px=0.0, **QUIET), 6).capture(cfg.p0_tcp)
    diff = cap.image.astype(float) - base.image.astype(float)
    assert 40 <= diff.max() <= 61
    lost = ~np.isfinite(cap.cloud[..., 2])
    assert lost.sum() == pytest.approx(np.pi * 2 * np.log(2) * 20.0**2, rel=0.3)
    assert diff[lost].min() > 25  # depth is lost where the spot is bright


def test_point_sampled_edges_agree_with_exact_coverage():
    kw = dict(blur_px=0.0, k1=-0.1, **QUIET)
    exact = SimRig(RigConfig(**kw), 1).capture(RigConfig().p0_tcp).image.astype(float)
    cfg = RigConfig(supersample=6, **kw)
    sampled = SimRig(cfg, 1).capture(cfg.p0_tcp).image.astype(float)
    d = sampled - exact
    edge = d != 0
    assert 1000 < edge.sum() < 20000  # only edge pixels change
    assert np.abs(d[edge]).mean() < 6.0  # a 36-sample quantisation step is 4.4 grey levels


def test_real_session_detects_everywhere_and_keeps_truth_out_of_meta():
    from calib_core.detect import detect_grid

    session, truth = simulate_session(7, config=rig_config("real", seed=7))
    assert set(session.meta) == {"source", "seed"}
    for st in session.stations + session.verification_stations:
        det = detect_grid(st.image, session.board)
        assert det.found, (st.name, det.reason)
        assert np.isnan(st.cloud[..., 2]).any()  # holes
    assert truth["config"]["realism"] == "real"
    assert truth["config"]["touch_noise_mm"] == pytest.approx(0.03)
    # the verification board is re-tilted within max_tilt_deg of the table's normal (base Z)
    tilts = []
    for seed in range(8):
        rig = SimRig(rig_config("real", seed=seed), seed)
        n = rig.random_board_pose()[:3, 2]
        tilts.append(np.degrees(np.arccos(np.clip(n[2], -1, 1))))
    assert max(tilts) <= 10.0 + 1e-9 and max(tilts) > 2.0


def test_cli_simulate_real_writes_no_noise_into_meta(tmp_path, capsys):
    from calib_core.formats import read_bundle, read_ground_truth

    out = tmp_path / "real"
    assert cli_main(["simulate", str(out), "--realism", "real", "--seed", "2"]) == 0
    session = read_bundle(out)
    assert not any(k in session.meta for k in NOISE_KEYS)
    truth = read_ground_truth(out)
    assert truth["config"]["realism"] == "real"
    assert truth["config"]["robot_repeatability_mm"] == pytest.approx(0.005)
    assert truth["config"]["vignetting"] >= 0.25
    out2 = tmp_path / "ideal"
    assert cli_main(["simulate", str(out2), "--seed", "2"]) == 0
    assert read_ground_truth(out2)["config"]["realism"] == "ideal"
    assert not any(k in read_bundle(out2).meta for k in NOISE_KEYS)
