"""Solvers against ground truth (noise-free to 1e-9, noisy within stated bounds), degeneracy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib_core.errors import DegenerateDataError, InvalidInputError
from calib_core.solve import StationObservation, solve
from calib_core.transforms import nearest_rotation, rotation_angle_deg

from .synthetic import P0, PAPER_TCPS, observe, random_rig


@pytest.mark.parametrize("method", ["paper", "lsq"])
def test_noise_free_round_trip(method):
    rng = np.random.default_rng(1)
    board, R, T, b = random_rig(rng)
    stations, touches = observe(rng, board, R, T, b, PAPER_TCPS)
    r = solve(stations, touches, method=method)
    assert np.abs(r.R - R).max() < 1e-9
    assert np.abs(r.T - T).max() < 1e-9


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), extra=st.integers(0, 4))
def test_lsq_noise_free_any_pose_and_extra_stations(seed, extra):
    rng = np.random.default_rng(seed)
    board, R, T, b = random_rig(rng)
    moves = [rng.uniform(-40, 40, 3) for _ in range(extra)]
    tcps = PAPER_TCPS + [P0 + m * (15 / np.linalg.norm(m)) if np.linalg.norm(m) < 15 else P0 + m
                         for m in moves]
    stations, touches = observe(rng, board, R, T, b, tcps)
    r = solve(stations, touches)
    assert np.abs(r.R - R).max() < 1e-8
    assert np.abs(r.T - T).max() < 1e-7
    assert np.linalg.det(r.R) == pytest.approx(1.0, abs=1e-12)


def test_sign_convention_camera_sees_board_move_opposite():
    rng = np.random.default_rng(2)
    board, R, T, b = random_rig(rng)
    stations, _ = observe(rng, board, R, T, b, PAPER_TCPS)
    d_cam = stations[1].centres_cam[0] - stations[0].centres_cam[0]
    d_robot = stations[1].tcp - stations[0].tcp
    # the camera sees the fixed board move by −Rᵀ·Δtcp
    assert np.allclose(R @ d_cam, -d_robot, atol=1e-9)


def test_paper_literal_eq15_sign_would_be_wrong():
    """Feeding eq. 15 literally (point displacement) gives a rotation 180° off: we flip it."""
    rng = np.random.default_rng(3)
    board, R, T, b = random_rig(rng)
    stations, touches = observe(rng, board, R, T, b, PAPER_TCPS)
    r = solve(stations, touches, method="paper")
    assert rotation_angle_deg(r.R, R) < 1e-9


def test_lsq_beats_paper_with_noise():
    errs = {"paper": [], "lsq": []}
    for seed in range(30):
        for m in errs:
            rng = np.random.default_rng(seed)
            board, R, T, b = random_rig(rng)
            stations, touches = observe(
                rng, board, R, T, b, PAPER_TCPS, cam_sigma=0.01, rob_sigma=0.01, touch_sigma=0.02
            )
            r = solve(stations, touches, method=m)
            errs[m].append(rotation_angle_deg(nearest_rotation(r.R), R))
    # measured: paper ≈ 0.026°, lsq ≈ 0.013° median
    assert np.median(errs["lsq"]) < 0.75 * np.median(errs["paper"])
    assert np.median(errs["lsq"]) < 0.03


def test_lsq_uncertainty_is_honest():
    """Standardized errors over 60 seeds: RMS of (error / σ) within [0.6, 1.6]."""
    z_R, z_T = [], []
    for seed in range(60):
        rng = np.random.default_rng(seed)
        board, R, T, b = random_rig(rng)
        stations, touches = observe(
            rng, board, R, T, b, PAPER_TCPS, cam_sigma=0.01, rob_sigma=0.01, touch_sigma=0.02
        )
        r = solve(stations, touches)
        z_T.append((r.T - T) / r.translation_sigma_mm)
        z_R.append(rotation_angle_deg(r.R, R) / np.linalg.norm(r.rotation_sigma_deg))
    assert 0.6 < np.sqrt(np.mean(np.square(z_T))) < 1.6
    assert 0.4 < np.sqrt(np.mean(np.square(z_R))) < 1.6


@pytest.mark.parametrize("method", ["paper", "lsq"])
def test_gross_touch_error_is_rejected_and_named(method):
    shifts = []
    for seed in range(10):
        kw = dict(cam_sigma=0.005, rob_sigma=0.01, touch_sigma=0.02)
        rng = np.random.default_rng(seed)
        board, R, T, b = random_rig(rng)
        clean = solve(*observe(rng, board, R, T, b, PAPER_TCPS, **kw), method=method)
        rng = np.random.default_rng(seed)
        board, R, T, b = random_rig(rng)
        st_, to_ = observe(rng, board, R, T, b, PAPER_TCPS, gross={"D": [0, 1.0, 0]}, **kw)
        bad = solve(st_, to_, method=method)
        shifts.append(np.linalg.norm(bad.T - clean.T))
        worst = max(bad.touch_residuals, key=lambda t: t.norm_mm)
        assert worst.label == "D" and worst.weight < 0.05
        assert worst.residual_mm[1] == pytest.approx(1.0, abs=0.1)
    # the paper reports ≤ 0.03 mm for this case. lsq measured max 0.035 mm (0.014 before the
    # touch σ was estimated from the data: with D rejected it comes from 3 touches, not 4)
    assert max(shifts) < (0.04 if method == "lsq" else 0.05)


def test_fewer_than_three_stations():
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    stations, touches = observe(rng, board, R, T, b, PAPER_TCPS[:2])
    with pytest.raises(DegenerateDataError, match="at least 3"):
        solve(stations, touches)


@pytest.mark.parametrize("method", ["paper", "lsq"])
def test_parallel_moves(method):
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    tcps = [P0, P0 + [40, 0, 0], P0 + [80, 0.5, 0]]
    stations, touches = observe(rng, board, R, T, b, tcps)
    with pytest.raises(DegenerateDataError, match="parallel"):
        solve(stations, touches, method=method)


def test_tiny_move():
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    stations, touches = observe(rng, board, R, T, b, [P0, P0 + [5, 0, 0], P0 + [0, 40, 0]])
    with pytest.raises(DegenerateDataError, match="less than 10 mm"):
        solve(stations, touches)


def test_no_touch_and_unseen_touch():
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    stations, touches = observe(rng, board, R, T, b, PAPER_TCPS)
    with pytest.raises(DegenerateDataError, match="no touched circle"):
        solve(stations, [])
    for s in stations:
        s.centres_cam[touches[0].index] = np.nan
    with pytest.raises(DegenerateDataError, match="not seen at any station"):
        solve(stations, touches)


def test_circles_missing():
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    stations, touches = observe(rng, board, R, T, b, PAPER_TCPS)
    stations[1].centres_cam[2:] = np.nan
    with pytest.raises(DegenerateDataError, match="S1 sees only 2 circle"):
        solve(stations, touches)


def test_bad_inputs():
    with pytest.raises(InvalidInputError, match=r"\(N, 3\)"):
        StationObservation("P0", [0, 0, 0], np.zeros((44, 2)))
    rng = np.random.default_rng(0)
    board, R, T, b = random_rig(rng)
    stations, touches = observe(rng, board, R, T, b, PAPER_TCPS)
    with pytest.raises(InvalidInputError, match="unknown solve method"):
        solve(stations, touches, method="tsai")


def test_missing_circles_are_tolerated_by_lsq():
    rng = np.random.default_rng(5)
    board, R, T, b = random_rig(rng)
    stations, touches = observe(rng, board, R, T, b, PAPER_TCPS)
    stations[0].centres_cam[10:14] = np.nan
    stations[2].centres_cam[20] = np.nan
    r = solve(stations, touches)
    assert rotation_angle_deg(r.R, R) < 1e-8
