"""Formats findings of issue #12: looping TIFF IFDs, LZW/deflate TIFFs, no library reprs."""

from __future__ import annotations

import io
import re
import struct

import numpy as np
import pytest
import tifffile

from calib_core.errors import InvalidInputError
from calib_core.formats import load_cloud
from calib_core.formats._io import plain_detail
from calib_core.formats.images import load_image
from calib_core.formats.tiff import read_tiff_array

INTR = {"fx": 500.0, "fy": 500.0, "cx": 2.0, "cy": 2.0}
REPR = re.compile(r"<[^>]*(object at|: \d+>)|\bb'\\x|site-packages")


def _looping_tiff(self_loop: bool = True) -> bytes:
    buf = io.BytesIO()
    tifffile.imwrite(buf, np.full((4, 4), 500, np.float32))
    d = bytearray(buf.getvalue())
    off = struct.unpack("<I", d[4:8])[0]
    n = struct.unpack("<H", d[off:off + 2])[0]
    at = off + 2 + n * 12
    d[at:at + 4] = struct.pack("<I", off if self_loop else len(d) + 100)
    return bytes(d)


def test_looping_ifd_chain_is_refused_not_a_4x4_depth_map():
    data = _looping_tiff()
    with pytest.raises(InvalidInputError, match="IFD chain loops") as e:
        load_cloud(data, name="d.tif", intrinsics=INTR)
    assert e.value.fields["message_code"] == "err_tiff_ifd_loop"
    with pytest.raises(InvalidInputError, match="IFD chain loops"):
        load_image(data, name="d.tif")
    # a next-IFD offset past the end is not a loop: the first page still reads
    assert read_tiff_array(_looping_tiff(self_loop=False), name="d.tif").shape == (4, 4)


@pytest.mark.parametrize("compression", ["lzw", "zlib", "zstd"])
def test_compressed_tiff_images_and_depth_maps_read(compression):
    img = (np.arange(64 * 48, dtype=np.uint32) % 65535).astype(np.uint16).reshape(48, 64)
    buf = io.BytesIO()
    tifffile.imwrite(buf, img, compression=compression)
    assert np.array_equal(load_image(buf.getvalue(), name="i.tif"), img)
    depth = np.full((48, 64), 600.0, np.float32)
    buf = io.BytesIO()
    tifffile.imwrite(buf, depth, compression=compression)
    c = load_cloud(buf.getvalue(), name="d.tif", intrinsics={**INTR, "cx": 32.0, "cy": 24.0})
    assert np.allclose(c.xyz[..., 2], 600.0)


def test_plain_detail_drops_library_internals():
    assert plain_detail("bad <COMPRESSION.LZW: 5> strip") == "bad LZW strip"
    assert "0x" not in plain_detail("header: <ast.Call object at 0x7f12ab34>")
    assert "\\x93" not in plain_detail("expected b'\\x93NUMPY', got b'\\x00ab'")
    assert "site-packages" not in plain_detail("/x/.venv/lib/python3.12/site-packages/a.py: no")


@pytest.mark.parametrize("data,name", [
    (b"\x93NUMPY\x01\x00\x10\x00{'descr': f(), 'fortran_order': False, 'shape': (1,)}", "c.npy"),
    (b"\x93NUMPY\x01\x00\x08\x00" + b"\xff" * 40, "c.npy"),
    (b"PK\x03\x04" + b"\x00" * 40, "c.npz"),
    (b"II*\x00\x08\x00\x00\x00\x01\x00\x03\x01\x03\x00\x01\x00\x00\x00\x05\x00\x00\x00", "d.tif"),
])
def test_reader_errors_carry_no_library_reprs(data, name):
    with pytest.raises(InvalidInputError) as e:
        load_cloud(data, name=name, intrinsics=INTR)
    assert not REPR.search(e.value.message), e.value.message


def test_tiff_image_declaring_more_strips_than_it_holds_is_refused():
    """Found by the images fuzzer: 313 bytes saying 1 310 726 rows (218 455 strips, one
    present) decoded to a 10 MB zero-filled image through a 47 MB peak."""
    buf = io.BytesIO()
    tifffile.imwrite(buf, np.zeros((6, 8), np.uint8), compression="lzw")
    data = bytearray(buf.getvalue())
    ifd = struct.unpack_from("<I", data, 4)[0]
    for k in range(struct.unpack_from("<H", data, ifd)[0]):
        at = ifd + 2 + 12 * k
        tag, typ = struct.unpack_from("<HH", data, at)
        if tag == 257:  # ImageLength
            struct.pack_into("<I" if typ == 4 else "<H", data, at + 8, 1_310_726)
    with pytest.raises(InvalidInputError) as e:
        load_image(bytes(data), name="x.tif")
    assert e.value.fields["message_code"] == "err_tiff_missing_strips", e.value.message


@pytest.mark.parametrize("detail", [
    "header " + repr(bytes(range(256)) * 256),  # a 64 KB zip member name, as zipfile says it
    "/a" * 32000,  # a path-like run with no library path in it
])
def test_error_detail_scrubbing_is_linear(detail):
    """Found by the npz fuzzer: the bytes-repr pattern backtracked exponentially on a long
    repr full of backslashes, the library-path pattern was quadratic on "/a/a/a…"; one
    BadZipFile text took minutes."""
    import time

    t0 = time.perf_counter()
    out = plain_detail(detail)
    assert time.perf_counter() - t0 < 1.0 and "\\x" not in out


def test_bundle_zip_member_with_an_empty_name_is_not_a_crash():
    """Found by the bundle fuzzer (case 7 580): a member named "" made ZipInfo.is_dir()
    raise IndexError out of read_bundle; now it is skipped and the bundle judged as usual."""
    import zipfile

    from calib_core.errors import CalibError
    from calib_core.formats import read_bundle

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("session.json", b"{}")
        z.writestr(zipfile.ZipInfo(""), b"data")
    with pytest.raises(CalibError, match="session.json"):
        read_bundle(buf.getvalue())
