"""Real files (../shared/data/real): PCL organized clouds, Open3DV/Xema structured-light data.

Every Open3DV representation of eye_to_hand station 0 must give the same XYZ as the
reference ``e2h_pos0_xyz_mm_organized.npz``:
- binary_compressed full frame and binary ROI: bit-identical;
- ascii step-2 ROI: within 1.5e-4 mm (written with 4 decimals: ≤ 5e-5 mm, plus float32
  rounding of ~6e-5 mm at 1.2 m);
- depth TIFF (m) + param.txt intrinsics: within 1e-4 mm (float32 evaluation order; measured
  3e-5 mm), same NaN mask.
ROI crops per the data README: u0 = 206, v0 = 145, 474×384; step 2 → 237×192.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from calib_core.errors import InvalidInputError
from calib_core.formats import (
    image_from_intensity,
    load_cloud,
    load_image,
    read_bundle,
    read_param_txt,
)

pytestmark = pytest.mark.realdata
U0, V0, W_ROI, H_ROI = 206, 145, 474, 384


@pytest.fixture(scope="module")
def o3dv(real_data):
    return real_data / "open3dv_xema_handeye"


@pytest.fixture(scope="module")
def reference(o3dv):
    c = load_cloud(o3dv / "derived" / "e2h_pos0_xyz_mm_organized.npz")
    assert c.xyz.shape == (768, 1022, 3) and c.intensity.dtype == np.uint8
    return c


@pytest.mark.parametrize(
    ("file", "fraction", "image"),
    [
        ("table_scene_mug_stereo_textured.pcd", 0.681, "rgba"),
        ("milk_cartoon_all_small_clorox.pcd", 0.786, "rgba"),
        ("office1.pcd", 0.828, "rgb"),
    ],
)
def test_pcl_binary_compressed_in_metres(real_data, file, fraction, image):
    path = real_data / "pcl_organized" / file
    c = load_cloud(path, units="m")
    assert c.format == "pcd-binary_compressed" and c.shape == (480, 640)
    assert c.units_detected == "m" and abs(c.valid_fraction - fraction) < 0.001
    assert c.fields == ("x", "y", "z", image) and c.image.shape == (480, 640, 3)
    assert 300 < np.nanmedian(c.xyz[..., 2]) < 5000  # now mm
    assert c.image.std() > 10  # real colours, not zeros
    with pytest.raises(InvalidInputError, match="suggests metres, but units 'mm' were declared"):
        load_cloud(path)


def test_office1_viewpoint_w0_is_ignored(real_data):
    c = load_cloud(real_data / "pcl_organized" / "office1.pcd", units="m")
    assert c.meta["viewpoint"] == [0, 0, 0, 0, 1, 0, 0] and not c.meta["viewpoint_identity"]


def test_unorganized_ascii_rejected(real_data):
    with pytest.raises(InvalidInputError,
                       match=r"sac_plane_test\.pcd: the cloud is unorganized \(WIDTH 3283 "
                             r"HEIGHT 1\): an organized cloud \(one point per image pixel"):
        load_cloud(real_data / "pcl_organized" / "sac_plane_test.pcd", units="m")


def test_open3dv_full_frame_pcd_bit_identical(o3dv, reference):
    c = load_cloud(o3dv / "derived" / "e2h_pos0_organized_xyzi_mm.pcd")
    assert c.format == "pcd-binary_compressed" and c.units_detected == "mm"
    assert c.xyz.tobytes() == reference.xyz.tobytes()
    assert abs(c.valid_fraction - 0.419) < 0.001
    gray = load_image(o3dv / "eye_to_hand" / "pos0.png")
    assert np.array_equal(image_from_intensity(c), gray)
    assert np.array_equal(reference.intensity, gray)


def test_open3dv_binary_roi(o3dv, reference):
    c = load_cloud(o3dv / "derived" / "e2h_pos0_board_roi_binary_mm.pcd")
    assert c.format == "pcd-binary" and c.shape == (H_ROI, W_ROI)
    crop = reference.xyz[V0 : V0 + H_ROI, U0 : U0 + W_ROI]
    assert c.xyz.tobytes() == crop.tobytes()
    roi_png = load_image(o3dv / "derived" / "e2h_pos0_board_roi.png")
    assert np.array_equal(roi_png, reference.intensity[V0 : V0 + H_ROI, U0 : U0 + W_ROI])


def test_open3dv_ascii_step2_roi(o3dv, reference):
    c = load_cloud(o3dv / "derived" / "e2h_pos0_board_roi_step2_ascii_mm.pcd")
    assert c.format == "pcd-ascii" and c.shape == (192, 237)
    crop = reference.xyz[V0 : V0 + H_ROI : 2, U0 : U0 + W_ROI : 2]
    assert np.array_equal(np.isnan(c.xyz), np.isnan(crop))
    assert np.nanmax(np.abs(c.xyz - crop)) < 1.5e-4


@pytest.mark.parametrize("file", ["pos0_depth_m.tiff", "pos0_depth_original.tiff"])
def test_open3dv_depth_tiff_with_param_txt(o3dv, reference, file):
    k = read_param_txt(o3dv / "eye_to_hand" / "param.txt")
    assert (k.fx, k.cx, k.cy) == (1767.42805098, 513.231979495, 373.3186764465)
    c = load_cloud(o3dv / "eye_to_hand" / file, units="m", intrinsics=k)
    assert c.format == "tiff-depth" and c.units_detected == "m"
    assert np.array_equal(np.isnan(c.xyz), np.isnan(reference.xyz))
    assert np.nanmax(np.abs(c.xyz - reference.xyz)) < 1e-4
    with pytest.raises(InvalidInputError, match=r"depth range 1\.\d\d–1\.\d\d suggests metres"):
        load_cloud(o3dv / "eye_to_hand" / file, intrinsics=k)


def test_open3dv_bundle_from_depth_tiffs(tmp_path, o3dv, reference):
    """A bundle of the real eye-to-hand captures: depth TIFFs in m + camera intrinsics."""
    k = read_param_txt(o3dv / "eye_to_hand" / "param.txt")
    stations = []
    for i in range(2):
        for src in (f"pos{i}.png", f"pos{i}_depth_m.tiff"):
            shutil.copy(o3dv / "eye_to_hand" / src, tmp_path / src)
        pose = [float(v) for v in (o3dv / "eye_to_hand" / f"pos{i}.txt").read_text().split()]
        stations.append({"name": f"P{i}", "tcp": pose[3:6], "image": f"pos{i}.png",
                         "cloud": f"pos{i}_depth_m.tiff", "units": "m"})
    shutil.copy(o3dv / "derived" / "e2h_pos0_organized_xyzi_mm.pcd", tmp_path / "p0.pcd")
    stations.append({"name": "P0-pcd", "tcp": [0, 0, 0], "cloud": "p0.pcd"})  # no image
    doc = {"format": "gantrycal.session", "version": 1, "units": "mm",
           "board": {"pattern": "asymmetric_circles", "cols": 7, "rows": 11, "spacing_mm": 20.0,
                     "diameter_mm": 15.0, "polarity": "light_on_dark"},
           "meta": {"camera_id": "xema", "created": "2024-09-01"},
           "camera": k.to_dict(),
           "calibration": {"touches": [{"corner": "A", "base": [1, 2, 3]}],
                           "stations": stations}}
    (tmp_path / "session.json").write_text(json.dumps(doc))
    s = read_bundle(tmp_path)
    assert [st.name for st in s.stations] == ["P0", "P1", "P0-pcd"]
    assert np.nanmax(np.abs(s.stations[0].cloud - reference.xyz)) < 1e-4
    assert np.array_equal(s.stations[2].image, reference.intensity)
    # the bundle-level camera block is kept in meta so a written bundle keeps it
    assert {k: v for k, v in s.meta.items() if k != "camera"} == {
        "camera_id": "xema", "created": "2024-09-01"}
    assert s.meta["camera"]["fx"] > 0
