"""TIFF clouds: depth map + intrinsics → XYZ, 3-channel XYZ, and the validation branches."""

from __future__ import annotations

import io
import struct

import cv2
import numpy as np
import pytest
import tifffile

from calib_core.errors import InvalidInputError, TooLargeError
from calib_core.formats import Intrinsics, intrinsics_from, load_cloud, read_param_txt
from calib_core.formats.tiff import depth_to_xyz, write_tiff_depth, write_tiff_xyz

from .conftest import synthetic_cloud

K = Intrinsics(600.0, 605.0, 20.3, 14.8, (-0.12, 0.05, 0.001, -0.0005, 0.01))


@pytest.fixture
def depth_mm():
    rng = np.random.default_rng(50)
    d = (800 + rng.normal(0, 5, (30, 40))).astype(np.float32)
    d[rng.random(d.shape) < 0.1] = 0
    return d


@pytest.mark.parametrize(("units", "scale"), [("mm", 1.0), ("m", 1e-3)])
def test_depth_backprojects_onto_the_pixels(depth_mm, units, scale):
    data = write_tiff_depth(depth_mm * np.float32(scale), compression="zlib")
    c = load_cloud(data, name="d.tiff", units=units, intrinsics=K)
    assert c.format == "tiff-depth" and c.units_detected == units
    valid = depth_mm > 0
    assert np.array_equal(np.isfinite(c.xyz[..., 2]), valid)
    assert np.allclose(c.xyz[..., 2][valid], depth_mm[valid], rtol=1e-6)
    # projecting the XYZ with the same K and distortion lands back on each pixel
    pts = c.xyz[valid].astype(np.float64)
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K.camera_matrix,
                              np.array(K.distortion))
    v, u = np.nonzero(valid)
    assert np.abs(uv.reshape(-1, 2) - np.stack([u, v], 1)).max() < 1e-3


def test_uint16_depth_and_dict_intrinsics(depth_mm):
    data = write_tiff_depth(np.round(depth_mm).astype(np.uint16))
    cam = {"fx": 600.0, "fy": 605.0, "cx": 20.3, "cy": 14.8, "distortion": []}
    c = load_cloud(data, name="d.tif", intrinsics=cam)
    z = c.xyz[..., 2]
    assert np.nanmax(np.abs(z - np.round(depth_mm))) == 0
    x_expected = (np.arange(40) - 20.3) / 600.0 * z[5]
    assert np.allclose(c.xyz[5, :, 0], x_expected, equal_nan=True, rtol=1e-5)
    assert intrinsics_from(np.array(K.camera_matrix)).fx == 600.0


@pytest.mark.parametrize("planar", [False, True])
def test_xyz_tiff_roundtrip(planar):
    xyz = synthetic_cloud(np.random.default_rng(51))
    c = load_cloud(write_tiff_xyz(xyz, planar=planar), name="x.tif")
    assert c.format == "tiff-xyz" and c.xyz.tobytes() == xyz.tobytes()


def test_depth_to_xyz_all_invalid_shape():
    out = depth_to_xyz(np.zeros((3, 4), np.float32), K)
    assert out.shape == (3, 4, 3) and np.isnan(out).all()


def _tiff(a, **kw) -> bytes:
    buf = io.BytesIO()
    tifffile.imwrite(buf, a, **kw)
    return buf.getvalue()


@pytest.mark.parametrize(
    ("data", "kwargs", "match"),
    [
        (write_tiff_depth(np.full((30, 40), 800, np.float32)), {},
         r"this is a depth map: turning it into XYZ needs the camera intrinsics"),
        (write_tiff_depth(np.full((30, 40), 800, np.float32)),
         {"intrinsics": Intrinsics(600, 600, 640, 480)},
         r"principal point \(cx 640, cy 480\) lies outside the 40×30 depth map"),
        (write_tiff_depth(np.full((30, 40), 0.8, np.float32)), {"intrinsics": K},
         r"depth range 0\.80–0\.80 suggests metres, but units 'mm' were declared"),
        (write_tiff_depth(np.full((30, 40), 800, np.float32)), {"intrinsics": K, "units": "m"},
         r"suggests millimetres, but units 'm'"),
        (write_tiff_depth(np.zeros((30, 40), np.float32)), {"intrinsics": K},
         "no valid pixel"),
        (write_tiff_depth(np.full((30, 40), np.nan, np.float32)), {"intrinsics": K},
         "no valid pixel"),
        (_tiff(np.zeros((30, 40), np.uint8)), {"intrinsics": K}, "must be float32 .* got uint8"),
        (_tiff(np.zeros((30, 40, 3), np.uint8), photometric="rgb"), {},
         r"must be float, got uint8 \(an RGB photo\?\)"),
        (_tiff(np.zeros((30, 40, 5), np.float32), photometric="minisblack", planarconfig="contig"),
         {}, "must be a depth map"),
        (b"II*\x00\x08\x00\x00\x00garbage", {}, "could not read the TIFF file"),
        (write_tiff_depth(np.full((30, 40), 800, np.float32)),
         {"intrinsics": {"fx": 1, "fy": 1, "cx": 1}}, r"camera\.cy: missing"),
    ],
)
def test_errors(data, kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        load_cloud(data, name="e.tiff", **kwargs)


def test_truncated_and_huge():
    data = write_tiff_depth(np.full((300, 400), 800, np.float32))
    with pytest.raises(InvalidInputError, match="e.tiff"):
        load_cloud(data[: len(data) // 3], name="e.tiff", intrinsics=K)
    # a header claiming 100000×100000 pixels: refused from the tags, nothing decoded
    big = _tiff(np.zeros((4, 4), np.float32))
    for tag in (256, 257):  # ImageWidth, ImageLength as LONG
        entry = struct.pack("<HHII", tag, 4, 1, 4)
        big = big.replace(entry, struct.pack("<HHII", tag, 4, 1, 100_000))
    with pytest.raises(TooLargeError, match="more than the limit"):
        load_cloud(big, name="big.tiff", intrinsics=K)


def test_param_txt(tmp_path):
    p = tmp_path / "param.txt"
    p.write_text("\n".join(map(str, [600, 0, 20, 0, 605, 15, 0, 0, 1, 0.1, 0.2, 0, 0, 0.3])))
    k = read_param_txt(p)
    assert (k.fx, k.fy, k.cx, k.cy, k.distortion) == (600, 605, 20, 15, (0.1, 0.2, 0, 0, 0.3))
    with pytest.raises(InvalidInputError, match="needs 14 numbers"):
        read_param_txt("1 2 3\n")
    with pytest.raises(InvalidInputError, match="not a list of numbers"):
        read_param_txt("1 2 x\n")
