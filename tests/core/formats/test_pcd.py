"""PCD reader and writer: round trips, extra fields, and every validation branch."""

from __future__ import annotations

import struct
import tracemalloc

import numpy as np
import pytest

from calib_core.errors import InvalidInputError, TooLargeError
from calib_core.formats import load_cloud
from calib_core.formats.pcd import write_pcd

from .conftest import synthetic_cloud

KINDS = ["ascii", "binary", "binary_compressed"]


@pytest.fixture
def xyz():
    return synthetic_cloud(np.random.default_rng(30))


@pytest.mark.parametrize("kind", KINDS)
def test_roundtrip_bit_identical(xyz, kind):
    gray = np.random.default_rng(1).integers(0, 256, xyz.shape[:2]).astype(np.float32)
    data = write_pcd(xyz, intensity=gray, data=kind)
    c = load_cloud(data, name="c.pcd")
    assert c.format == f"pcd-{kind}" and c.fields == ("x", "y", "z", "intensity")
    assert c.xyz.tobytes() == xyz.tobytes()  # %.9g round-trips float32 exactly
    assert np.array_equal(c.intensity, gray)
    assert c.meta["viewpoint_identity"]


@pytest.mark.parametrize("kind", KINDS)
def test_extra_fields_skipped(xyz, kind):
    rng = np.random.default_rng(2)
    h, w = xyz.shape[:2]
    bgr = rng.integers(0, 256, (h, w, 3), dtype=np.uint32)
    rgba = (np.uint32(255) << 24) | (bgr[..., 2] << 16) | (bgr[..., 1] << 8) | bgr[..., 0]
    extra = {
        "normal_x": rng.normal(size=(h, w)).astype(np.float32),
        "fpfh": rng.random((h, w, 33)).astype(np.float32),  # COUNT 33
        "label": rng.integers(0, 9, (h, w), dtype=np.uint8),  # 1-byte field: misaligned
        "rgba": rgba,
        "curvature": rng.random((h, w)).astype(np.float64),
    }
    c = load_cloud(write_pcd(xyz, extra=extra, data=kind), name="c.pcd")
    assert c.xyz.tobytes() == xyz.tobytes()
    assert c.intensity is None and np.array_equal(c.image, bgr.astype(np.uint8))
    assert c.fields == ("x", "y", "z", "normal_x", "fpfh", "label", "rgba", "curvature")
    # rgb packed in a float (PCL's PointXYZRGB), and PCL's "_" padding fields
    rgb_f = (rgba & 0xFFFFFF).view(np.float32)
    extra2 = {"_": np.zeros((h, w), np.float32), "rgb": rgb_f}
    data = write_pcd(xyz, extra=extra2, data="binary").replace(b"FIELDS x y z _ rgb",
                                                                 b"FIELDS x y z _ rgb")
    c = load_cloud(data, name="c.pcd")
    assert np.array_equal(c.image, bgr.astype(np.uint8))


def test_metres_and_crlf_header(xyz):
    data = write_pcd(xyz / 1000, data="binary")
    c = load_cloud(data.replace(b"\n", b"\r\n", 11), name="m.pcd", units="m")
    assert np.allclose(c.xyz, xyz, rtol=1e-6, equal_nan=True)
    with pytest.raises(InvalidInputError, match="suggests metres, but units 'mm'"):
        load_cloud(data, name="m.pcd")


def test_unorganized_rejected(xyz):
    flat = xyz.reshape(1, -1, 3)
    with pytest.raises(InvalidInputError,
                       match=r"u\.pcd: the cloud is unorganized \(WIDTH 1200 HEIGHT 1\): an "
                             r"organized cloud \(one point per image pixel.*cloud\[v, u\]"):
        load_cloud(write_pcd(flat, data="ascii"), name="u.pcd")


def _header(**over) -> bytes:
    h = {"VERSION": "0.7", "FIELDS": "x y z", "SIZE": "4 4 4", "TYPE": "F F F",
         "COUNT": "1 1 1", "WIDTH": "40", "HEIGHT": "30", "VIEWPOINT": "0 0 0 1 0 0 0",
         "POINTS": "1200", "DATA": "binary"}
    h.update(over)
    return "".join(f"{k} {v}\n" for k, v in h.items() if v is not None).encode()


def test_absurd_width_refused_without_allocating():
    tracemalloc.start()
    try:
        for kind in KINDS:
            data = _header(WIDTH="1000000000", HEIGHT="1000", POINTS="1000000000000",
                           DATA=kind) + b"\0" * 64
            with pytest.raises(TooLargeError, match=r"1000000000×1000 \(W×H\).* more than the "
                                                    r"limit of 50,000,000"):
                load_cloud(data, name="huge.pcd")
        # under the cap, but the compressed block cannot hold what the header promises
        data = _header(WIDTH="7000", HEIGHT="7000", POINTS="49000000", DATA="binary_compressed")
        data += struct.pack("<II", 16, 49_000_000 * 12) + b"\0" * 16
        with pytest.raises(InvalidInputError, match="cannot hold the 588,000,000 bytes"):
            load_cloud(data, name="bomb.pcd")
        data = _header(WIDTH="7000", HEIGHT="7000", POINTS="49000000") + b"\0" * 1000
        with pytest.raises(InvalidInputError, match="truncated"):
            load_cloud(data, name="short.pcd")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50 * 1024**2


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"FIELDS": None}, "no FIELDS line"),
        ({"WIDTH": None}, "no WIDTH line"),
        ({"SIZE": "4 4"}, "lists 3 FIELDS but 2 SIZE values"),
        ({"COUNT": "1 1"}, "lists 3 FIELDS but 2 COUNT values"),
        ({"TYPE": "F F X"}, "unsupported TYPE X SIZE 4"),
        ({"SIZE": "4 4 3"}, "unsupported TYPE F SIZE 3"),
        ({"WIDTH": "forty"}, "malformed PCD header"),
        ({"WIDTH": "0"}, "the cloud is empty"),
        ({"POINTS": "1000"}, r"POINTS 1000 is not WIDTH×HEIGHT = 40×30"),
        ({"DATA": "binary_lz4"}, "DATA 'binary_lz4' is not supported"),
        ({"FIELDS": "x y i", "TYPE": "F F F"}, "no 'z' field"),
        ({"COUNT": "2 1 1", "POINTS": "1200"}, "field 'x' must be a float with COUNT 1"),
    ],
)
def test_header_errors(over, match):
    with pytest.raises(InvalidInputError, match=match):
        load_cloud(_header(**over) + b"\0" * 20000, name="h.pcd")


def test_data_errors(xyz):
    with pytest.raises(InvalidInputError, match="no DATA line"):
        load_cloud(b"# .PCD v0.7\nVERSION 0.7\n", name="n.pcd")
    binary = write_pcd(xyz, data="binary")
    with pytest.raises(InvalidInputError,
                       match=r"truncated — the header promises 40×30 points × 12 bytes = 14,400 "
                             r"bytes, but the file has 14,300"):
        load_cloud(binary[:-100], name="t.pcd")
    comp = write_pcd(xyz, data="binary_compressed")
    with pytest.raises(InvalidInputError, match="truncated — the compressed block is"):
        load_cloud(comp[:-10], name="t.pcd")
    hdr_end = comp.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    with pytest.raises(InvalidInputError, match="no compressed-size words"):
        load_cloud(comp[: hdr_end + 4], name="t.pcd")
    csize, usize = struct.unpack_from("<II", comp, hdr_end)
    bad = comp[:hdr_end] + struct.pack("<II", csize, usize - 12) + comp[hdr_end + 8 :]
    with pytest.raises(InvalidInputError, match="holds 14,388 bytes but the header promises"):
        load_cloud(bad, name="t.pcd")
    corrupt = bytearray(comp)
    corrupt[hdr_end + 8 : hdr_end + 40] = b"\xff" * 32
    with pytest.raises(InvalidInputError, match="LZF-compressed data is corrupt"):
        load_cloud(bytes(corrupt), name="t.pcd")
    ascii_ = write_pcd(xyz, data="ascii")
    lines = ascii_.splitlines(keepends=True)
    with pytest.raises(InvalidInputError, match=r"promises 40×30 = 1,200 points of 3 values, "
                                                r"but the ascii data has 1,199 lines"):
        load_cloud(b"".join(lines[:-1]), name="a.pcd")
    with pytest.raises(InvalidInputError, match="malformed ascii data"):
        load_cloud(b"".join(lines[:-1]) + b"1 2\n", name="a.pcd")
    with pytest.raises(InvalidInputError, match="malformed ascii data"):
        load_cloud(b"".join(lines[:-1]) + b"1 2 abc\n", name="a.pcd")
    with pytest.raises(InvalidInputError, match="PCD DATA 'zip' is not supported"):
        write_pcd(xyz, data="zip")
