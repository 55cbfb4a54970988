"""Lifting sub-pixel centres into 3D: exactness on planes, NaN handling, real structured light."""

from __future__ import annotations

import numpy as np
import pytest

from calib_core.errors import InvalidInputError
from calib_core.lift import LIFT_METHODS, lift_bilinear, lift_centres, lift_nearest


def plane_cloud(H=120, W=160, f=300.0, depth=400.0, tilt=(0.1, -0.05), noise=0.0, seed=0):
    """Pinhole cloud of a tilted plane z = depth + a·x + b·y (camera mm), rays through pixels."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W].astype(float)
    dx, dy = (u - (W - 1) / 2) / f, (v - (H - 1) / 2) / f
    a, b = tilt
    t = depth / (1 - a * dx - b * dy)
    t = t + rng.normal(size=t.shape) * noise
    cloud = np.stack([dx * t, dy * t, t], axis=2).astype(np.float32)

    def truth(uc, vc):
        x, y = (uc - (W - 1) / 2) / f, (vc - (H - 1) / 2) / f
        tt = depth / (1 - a * x - b * y)
        return np.array([x * tt, y * tt, tt])

    return cloud, truth


def test_nearest_is_rounded_pixel_and_paper_index():
    cloud, _ = plane_cloud()
    c = np.array([[10.4, 20.6], [0.0, 0.0]])
    p = lift_nearest(cloud, c)
    assert np.array_equal(p[0], cloud[21, 10])
    # eq. 16 (row-major index v·W + u) picks the same point
    assert np.array_equal(p[0], cloud.reshape(-1, 3)[21 * cloud.shape[1] + 10])


def test_bilinear_equals_inverse_area_weights_and_handles_integers():
    cloud, _ = plane_cloud()
    u, v = 33.25, 40.75
    p = lift_bilinear(cloud, [[u, v]])[0]
    # eq. 17: W(i) = (1/S_i) / Σ 1/S_j with S_i the area of the sub-rectangle at corner i
    fu, fv = 0.25, 0.75
    corners = [(0, 0), (1, 0), (0, 1), (1, 1)]
    areas = [fu * fv, (1 - fu) * fv, fu * (1 - fv), (1 - fu) * (1 - fv)]
    w = np.array([1 / s for s in areas])
    w /= w.sum()
    expect = sum(wi * cloud[40 + dv, 33 + du] for wi, (du, dv) in zip(w, corners, strict=True))
    assert np.allclose(p, expect, atol=1e-4)
    # integer coordinates: an area is 0, no division by zero, the pixel itself
    assert np.allclose(lift_bilinear(cloud, [[12.0, 7.0]])[0], cloud[7, 12])


def test_bilinear_drops_nan_neighbours():
    cloud, _ = plane_cloud()
    cloud[41, 34] = np.nan
    p = lift_bilinear(cloud, [[33.5, 40.5]])[0]
    assert np.all(np.isfinite(p))
    cloud[40:42, 33:35] = np.nan
    assert np.all(np.isnan(lift_bilinear(cloud, [[33.5, 40.5]])[0]))


def test_plane_lift_exact_on_noise_free_plane():
    cloud, truth = plane_cloud()
    c = np.array([[50.3, 60.7], [100.1, 30.9], [80.5, 80.5]])
    p = lift_centres(cloud, c, method="plane", radius_px=10).points
    for (u, v), q in zip(c, p, strict=True):
        assert np.linalg.norm(q - truth(u, v)) < 2e-4  # float32 cloud at 400 mm


def test_plane_beats_bilinear_and_nearest_with_noise():
    cloud, truth = plane_cloud(noise=0.05, seed=3)
    rng = np.random.default_rng(4)
    c = np.column_stack([rng.uniform(20, 140, 60), rng.uniform(20, 100, 60)])
    err = {}
    for m in LIFT_METHODS:
        p = lift_centres(cloud, c, method=m, radius_px=10).points
        err[m] = np.median([np.linalg.norm(q - truth(u, v)) for (u, v), q in zip(c, p,
                                                                                 strict=True)])
    assert err["plane"] < 0.3 * err["bilinear"] < err["nearest"]


def test_plane_rejects_background_points_and_holes():
    cloud, truth = plane_cloud()
    cloud[:, 90:] = cloud[:, 90:] * 1.2  # a step 80 mm behind: another surface
    cloud[55:60, 40:52] = np.nan
    p = lift_centres(cloud, [[80.0, 57.0]], method="plane", radius_px=12).points[0]
    assert np.linalg.norm(p - truth(80.0, 57.0)) < 1e-3


def test_outside_image_and_bad_inputs():
    cloud, _ = plane_cloud()
    for m in LIFT_METHODS:
        assert np.all(np.isnan(lift_centres(cloud, [[-50.0, 10.0]], method=m).points))
    with pytest.raises(InvalidInputError, match="unknown lift method"):
        lift_centres(cloud, [[1.0, 1.0]], method="cubic")
    with pytest.raises(InvalidInputError, match=r"\(H, W, 3\)"):
        lift_centres(cloud[..., :2], [[1.0, 1.0]])
    with pytest.raises(InvalidInputError, match=r"\(N, 2\)"):
        lift_centres(cloud, [1.0, 1.0])


def test_real_structured_light_neighbour_spacing(real_data):
    """Open3DV Xema eye-to-hand station 0: neighbours in a row are 40 mm apart (README §2).

    Measured (this test prints it): plane and bilinear reproduce 40 mm to ≈0.1 mm std.
    """
    from calib_core.board import Board
    from calib_core.detect import detect_grid
    from calib_core.formats import load_cloud, load_image

    d = real_data / "open3dv_xema_handeye"
    img = load_image(d / "eye_to_hand" / "pos0.png")
    cloud = load_cloud(d / "derived" / "e2h_pos0_xyz_mm_organized.npz").xyz
    board = Board(cols=7, rows=11, spacing_mm=20.0, diameter_mm=15.0, polarity="light_on_dark")
    det = detect_grid(img, board)
    assert det.found
    stats = {}
    for m in LIFT_METHODS:
        p = lift_centres(cloud, det.centres_px, method=m).points.reshape(11, 7, 3)
        d_row = np.linalg.norm(np.diff(p, axis=1), axis=2).ravel()
        d_row = d_row[np.isfinite(d_row)]
        stats[m] = (d_row.mean(), d_row.std())
        print(f"{m}: neighbour spacing {d_row.mean():.3f} ± {d_row.std():.3f} mm (n={d_row.size})")
        assert abs(d_row.mean() - 40.0) < 0.5
    assert stats["plane"][1] <= stats["nearest"][1]
