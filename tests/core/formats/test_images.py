"""load_image (PNG, BMP, JPEG, TIFF; 8/16-bit; gray/colour) and image_from_intensity."""

from __future__ import annotations

import io
import struct

import cv2
import numpy as np
import pytest
import tifffile

from calib_core.errors import InvalidInputError, TooLargeError
from calib_core.formats import image_from_intensity, load_cloud, load_image, write_npy
from calib_core.formats.images import encode_png

from .conftest import synthetic_cloud

RNG = np.random.default_rng(20)
GRAY8 = RNG.integers(0, 256, (24, 32), dtype=np.uint8)
GRAY16 = RNG.integers(0, 65536, (24, 32), dtype=np.uint16)
BGR8 = RNG.integers(0, 256, (24, 32, 3), dtype=np.uint8)


@pytest.mark.parametrize("ext", [".png", ".bmp", ".tiff"])
@pytest.mark.parametrize("img", [GRAY8, BGR8], ids=["gray8", "bgr8"])
def test_lossless_roundtrip(tmp_path, ext, img):
    if ext == ".tiff":
        buf = io.BytesIO()
        tifffile.imwrite(buf, img[..., ::-1] if img.ndim == 3 else img,
                         photometric="rgb" if img.ndim == 3 else "minisblack")
        data = buf.getvalue()
    else:
        data = cv2.imencode(ext, img)[1].tobytes()
    (tmp_path / f"i{ext}").write_bytes(data)
    out = load_image(tmp_path / f"i{ext}")
    assert out.dtype == img.dtype and np.array_equal(out, img)  # colour comes back BGR
    assert np.array_equal(load_image(data), img)  # sniffed


@pytest.mark.parametrize("ext", [".png", ".tif"])
def test_16bit(ext):
    if ext == ".png":
        data = encode_png(GRAY16)
    else:
        buf = io.BytesIO()
        tifffile.imwrite(buf, GRAY16)
        data = buf.getvalue()
    out = load_image(data, name=f"x{ext}")
    assert out.dtype == np.uint16 and np.array_equal(out, GRAY16)


def test_jpeg_and_planar_tiff():
    smooth = cv2.GaussianBlur(BGR8, (0, 0), 3)
    data = cv2.imencode(".jpg", smooth, [cv2.IMWRITE_JPEG_QUALITY, 100])[1].tobytes()
    out = load_image(data, name="x.jpeg")
    assert out.shape == BGR8.shape and np.abs(out.astype(int) - smooth).mean() < 2
    buf = io.BytesIO()
    tifffile.imwrite(buf, np.moveaxis(BGR8[..., ::-1], 2, 0), photometric="rgb",
                     planarconfig="separate")
    assert np.array_equal(load_image(buf.getvalue(), name="p.tif"), BGR8)


def test_image_errors():
    with pytest.raises(InvalidInputError, match=r"x\.gif: unknown image format '\.gif'"):
        load_image(b"GIF89a", name="x.gif")
    png = encode_png(GRAY8)
    with pytest.raises(InvalidInputError, match="could not decode the PNG image"):
        load_image(png[:60], name="x.png")
    with pytest.raises(InvalidInputError, match="could not read the TIFF image"):
        load_image(b"II*\x00garbage", name="x.tif")
    buf = io.BytesIO()
    tifffile.imwrite(buf, np.zeros((4, 4), np.float32))
    with pytest.raises(InvalidInputError, match="float32; only 8- or 16-bit .*depth map"):
        load_image(buf.getvalue(), name="d.tif")
    big = bytearray(png)
    big[16:24] = struct.pack(">II", 100_000, 100_000)
    with pytest.raises(TooLargeError, match="100000×100000"):
        load_image(bytes(big), name="big.png")


def test_image_from_intensity_conversions():
    f = np.array([[0.0, 0.5], [1.0, np.nan]], np.float32)
    assert image_from_intensity(f).tolist() == [[0, 128], [255, 0]]
    assert image_from_intensity(np.array([[0.0, 200.0]])).dtype == np.uint8
    assert image_from_intensity(np.array([[0.0, 4000.0]])).dtype == np.uint16
    assert image_from_intensity(np.array([[-1.0, 1e6]])).tolist() == [[0, 255]]
    assert image_from_intensity(GRAY16) is GRAY16
    with pytest.raises(InvalidInputError, match="no finite value"):
        image_from_intensity(np.full((2, 2), np.nan))
    with pytest.raises(InvalidInputError, match=r"must be \(H, W\)"):
        image_from_intensity(np.zeros((2, 2, 2)))
    cloud = load_cloud(write_npy(synthetic_cloud(np.random.default_rng(0))), name="c.npy")
    with pytest.raises(InvalidInputError, match="c.npy: no image was given and the cloud has no"):
        image_from_intensity(cloud)
