"""load_cloud dispatcher, npy/npz readers and the common checks of finish_cloud."""

from __future__ import annotations

import io

import numpy as np
import pytest

from calib_core.errors import InvalidInputError, TooLargeError
from calib_core.formats import load_cloud, write_npy, write_npz
from calib_core.formats.clouds import detect_units

from .conftest import synthetic_cloud


@pytest.fixture
def xyz():
    return synthetic_cloud(np.random.default_rng(10))


def test_npy_roundtrip_bit_identical(tmp_path, xyz):
    p = tmp_path / "c.npy"
    p.write_bytes(write_npy(xyz))
    c = load_cloud(p)
    assert c.xyz.dtype == np.float32 and c.xyz.tobytes() == xyz.tobytes()
    assert (c.format, c.source, c.units_detected, c.intensity) == ("npy", "c.npy", "mm", None)
    assert c.shape == (30, 40) and 0.85 < c.valid_fraction < 0.95
    # bytes, by name or by content
    assert load_cloud(write_npy(xyz), name="c.npy").xyz.tobytes() == xyz.tobytes()
    assert load_cloud(write_npy(xyz)).format == "npy"


def test_npz_roundtrip_with_intensity(xyz):
    gray = np.arange(30 * 40, dtype=np.uint16).reshape(30, 40)
    for compressed in (False, True):
        c = load_cloud(write_npz(xyz, gray, compressed=compressed), name="c.npz")
        assert c.xyz.tobytes() == xyz.tobytes() and np.array_equal(c.intensity, gray)
        assert c.fields == ("intensity", "xyz")
    buf = io.BytesIO()
    np.savez(buf, xyz=xyz, image=np.zeros((30, 40, 3), np.uint8))
    assert load_cloud(buf.getvalue(), name="c.npz").image.shape == (30, 40, 3)


def test_float64_metres_converted(xyz):
    c = load_cloud(write_npy(xyz.astype(np.float64) / 1000), name="m.npy", units="m")
    assert np.allclose(c.xyz, xyz, equal_nan=True, rtol=1e-6)
    assert c.units_detected == "m"


def test_invalid_encodings_become_nan(xyz):
    xyz = xyz.copy()
    xyz[0, 0] = (0, 0, 0)
    xyz[0, 1] = (np.inf, 1, 1)
    xyz[0, 2] = (1, -np.inf, 1)
    xyz[0, 3] = (1, 1, np.nan)
    c = load_cloud(write_npy(xyz), name="c.npy")
    assert np.isnan(c.xyz[0, :4]).all()


def test_units_contradiction_refused_both_ways(xyz):
    with pytest.raises(InvalidInputError,
                       match=r"c\.npy: the cloud's depth range 0\.\d\d–0\.\d\d suggests metres, "
                             r"but units 'mm' were declared: set \"units\": \"m\""):
        load_cloud(write_npy(xyz / 1000), name="c.npy")
    with pytest.raises(InvalidInputError,
                       match=r"depth range \d+–\d+ suggests millimetres, but units 'm' were"):
        load_cloud(write_npy(xyz), name="c.npy", units="m")
    with pytest.raises(InvalidInputError, match="units 'cm' are not supported"):
        load_cloud(write_npy(xyz), name="c.npy", units="cm")
    assert detect_units(15.0) == "unknown" and detect_units(float("nan")) == "unknown"


@pytest.mark.parametrize(
    ("array", "match"),
    [
        (np.zeros((30, 40), np.float32), r"shape \(H, W, 3\), got \(30, 40\)"),
        (np.zeros((30, 40, 4), np.float32), r"got \(30, 40, 4\)"),
        (np.full((30, 40, 3), 500, np.int16), "must be float .* got int16"),
        (np.full((30, 40, 3), np.nan, np.float32), "no valid point"),
        (np.zeros((30, 40, 3), np.float32), "no valid point"),
    ],
)
def test_bad_arrays(array, match):
    buf = io.BytesIO()
    np.save(buf, array)
    with pytest.raises(InvalidInputError, match=match):
        load_cloud(buf.getvalue(), name="bad.npy")


def test_image_shape_mismatch(xyz):
    with pytest.raises(InvalidInputError, match=r"the cloud is 40×30 but the image is 41×30"):
        load_cloud(write_npy(xyz), name="c.npy", image_shape=(30, 41))


def test_pickle_truncated_and_absurd_npy(xyz):
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(InvalidInputError, match="pickled data is never loaded"):
        load_cloud(buf.getvalue(), name="p.npy")
    data = write_npy(xyz)
    with pytest.raises(InvalidInputError, match=r"truncated — the header promises shape"):
        load_cloud(data[:-100], name="t.npy")
    with pytest.raises(InvalidInputError, match="not a valid .npy"):
        load_cloud(b"\x93NUMPYgarbage", name="g.npy")
    huge = data.replace(b"(30, 40, 3)", b"(90000, 90000, 3)".ljust(11)[:11], 1)
    header = np.lib.format.header_data_from_array_1_0(xyz)
    header["shape"] = (100000, 100000, 3)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    with pytest.raises(TooLargeError, match="larger than the limit"):
        load_cloud(buf.getvalue(), name="h.npy")
    del huge


def test_npz_problems(xyz):
    buf = io.BytesIO()
    np.savez(buf, points=xyz)
    with pytest.raises(InvalidInputError, match=r"no array named 'xyz' \(found \['points'\]\)"):
        load_cloud(buf.getvalue(), name="c.npz")
    with pytest.raises(InvalidInputError, match="not a valid .npz"):
        load_cloud(b"PK\x03\x04junk", name="c.npz")
    buf = io.BytesIO()
    np.savez(buf, xyz=xyz, intensity=np.zeros((30, 40, 2)))
    with pytest.raises(InvalidInputError, match=r"c.npz: the intensity must be \(H, W\)"):
        load_cloud(buf.getvalue(), name="c.npz")
    buf = io.BytesIO()
    np.savez(buf, xyz=xyz, intensity=np.zeros((30, 41)))
    with pytest.raises(InvalidInputError, match=r"intensity is 41×30 but the cloud is 40×30"):
        load_cloud(buf.getvalue(), name="c.npz")
    data = write_npz(xyz, compressed=True)
    with pytest.raises(InvalidInputError, match="c.npz"):
        load_cloud(data[: len(data) // 2], name="c.npz")


def test_unknown_extension_and_missing_file(tmp_path, xyz):
    with pytest.raises(InvalidInputError, match=r"c\.xyz: unknown point-cloud format '\.xyz'"):
        load_cloud(write_npy(xyz), name="c.xyz")
    with pytest.raises(InvalidInputError, match=r"unknown point-cloud format '\(no extension\)'"):
        load_cloud(b"hello world")
    with pytest.raises(InvalidInputError, match="file not found"):
        load_cloud(tmp_path / "absent.npy")
