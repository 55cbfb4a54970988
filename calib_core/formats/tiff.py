"""TIFF clouds: a one-channel depth map + intrinsics → organized XYZ, or a 3-channel XYZ image.

Depth map (float32/float64 in m or mm, or uint16 in mm; 0, negative or non-finite =
invalid), as structured-light cameras export it, registered pixel for pixel to the image.
Back-projection (the same as the real-data derivation): pixel (u, v) → ``cv2.undistortPoints``
with K and (k1, k2, p1, p2, k3) → normalized (x', y'); then ``X = x'·Z``, ``Y = y'·Z``, ``Z`` =
depth in mm.

XYZ image: three float channels X, Y, Z per pixel (contiguous (H, W, 3) or planar
(3, H, W)), as Halcon's ``xyz`` export and Mech-Eye-style point-cloud TIFFs write it.

Deflate-compressed float TIFFs with the floating-point predictor (predictor 3) normally
need the ``imagecodecs`` package; without it this module undoes the predictor itself.
"""

from __future__ import annotations

import io
import math
import struct
import zlib

import cv2
import numpy as np
import tifffile

from ..errors import CalibError, InvalidInputError
from ._io import plain_detail
from .cloud import CloudData, check_units, check_units_match, finish_cloud
from .intrinsics import Intrinsics, intrinsics_from
from .limits import check_pixels


def _bad(name: str, what: str | None = None, hint: str = "", *, code: str | None = None,
         params: dict | None = None, hint_code: str | None = None, **fields) -> InvalidInputError:
    """``code``/``params``/``hint_code``: the sentence codes (calib_core/catalog/), rendered from
    the catalog; ``what``/``hint`` only for a message without a code yet."""
    return InvalidInputError(None if code else f"{name}: {what}",
                             hint=hint or ("export the depth map again as a "
                             "float32 TIFF"), file=name,
                             message_code=code, params={"name": name, **(params or {})},
                             hint_code=hint_code
                             or (None if hint else "hint_tiff_export"), **fields)


def _undo_float_predictor(tf: tifffile.TiffFile, page, name: str) -> np.ndarray:
    """Decode a striped Deflate (or uncompressed) TIFF page with predictor 3 (TIFF TN3)."""
    h, w = page.imagelength, page.imagewidth
    spp, bps = page.samplesperpixel, page.bitspersample // 8
    if page.is_tiled or page.compression not in (1, 8, 32946) or page.planarconfig != 1:
        raise _bad(name, code="err_tiff_needs_imagecodecs", hint_code="hint_tiff_imagecodecs",
                   hint_params={"command": "pip install imagecodecs"})
    fh = tf.filehandle
    rows_per_strip = min(page.rowsperstrip or h, h)
    out = np.empty((h, w * spp * bps), np.uint8)
    row = 0
    for off, cnt in zip(page.dataoffsets, page.databytecounts, strict=True):
        fh.seek(off)
        raw = fh.read(cnt)
        try:
            raw = zlib.decompress(raw) if page.compression != 1 else raw
        except zlib.error as e:
            raise _bad(name, code="err_tiff_corrupt_strip",
                       params={"detail": plain_detail(e)}) from None
        r = min(rows_per_strip, h - row)
        need = r * w * spp * bps
        if len(raw) < need:
            raise _bad(name, code="err_tiff_truncated_strip")
        out[row : row + r] = np.frombuffer(raw, np.uint8, count=need).reshape(r, -1)
        row += r
    # bytes were differenced with stride spp, after shuffling to [MSB of all samples] …
    acc = np.cumsum(out.reshape(h, -1, spp), axis=1, dtype=np.uint8).reshape(h, bps, w * spp)
    be = np.ascontiguousarray(acc.transpose(0, 2, 1))
    arr = be.view(f">f{bps}").reshape(h, w, spp) if spp > 1 else be.view(f">f{bps}").reshape(h, w)
    return arr.astype(f"=f{bps}")


#: more IFDs than any camera file has (one page per image): beyond it, refuse
MAX_IFDS = 4096


def check_ifd_chain(data: bytes, *, name: str) -> None:
    """Walk the TIFF's IFD chain from the header: refuse a loop (an IFD pointing back to an
    earlier one) or more than ``MAX_IFDS`` IFDs (an offset outside the file: the reader's
    "could not read").

    A looping chain is a corrupt (or hostile) file; libraries stop at the loop and read
    whatever the last IFD describes, which is how a loop became "a 4×4 depth map".

    Raises
    ------
    InvalidInputError
        ``err_tiff_ifd_loop`` or ``err_tiff_ifd_many``.
    """
    if len(data) < 8 or data[:2] not in (b"II", b"MM"):
        return  # not a TIFF header: the reader says so
    e = "<" if data[:2] == b"II" else ">"
    big = struct.unpack(e + "H", data[2:4])[0] == 43
    if big:
        if len(data) < 16:
            return
        offset = struct.unpack(e + "Q", data[8:16])[0]
        cnt_fmt, cnt_size, entry, next_fmt, next_size = "Q", 8, 20, "Q", 8
    else:
        offset = struct.unpack(e + "I", data[4:8])[0]
        cnt_fmt, cnt_size, entry, next_fmt, next_size = "H", 2, 12, "I", 4
    seen: set[int] = set()
    while offset:
        if offset in seen:
            raise _ifd_error(name, "err_tiff_ifd_loop")
        if len(seen) >= MAX_IFDS:
            raise _ifd_error(name, "err_tiff_ifd_many", max=str(MAX_IFDS))
        if offset + cnt_size > len(data):
            return  # truncated: the reader says it cannot read the file
        seen.add(offset)
        n = struct.unpack(e + cnt_fmt, data[offset:offset + cnt_size])[0]
        at = offset + cnt_size + n * entry
        if at + next_size > len(data):
            return
        offset = struct.unpack(e + next_fmt, data[at:at + next_size])[0]


def check_segments(page, *, name: str) -> None:
    """Refuse a page whose strips/tiles do not cover its declared size (a 300-byte file that
    says 1 310 726 rows in 218 455 strips and holds one): tifffile would fill the rest with
    zeros, allocating the whole image for data that is not there."""
    need = math.prod(page.chunked) if page.chunked else 0
    have = min(len(page.dataoffsets), len(page.databytecounts))
    if have < need:
        raise _ifd_error(name, "err_tiff_missing_strips", need=str(need), have=str(have))


def _ifd_error(name: str, code: str, **params) -> InvalidInputError:
    return _bad(name, code=code, params=params, hint_code="hint_corrupt_export_again")


def read_tiff_array(data: bytes, *, name: str) -> np.ndarray:
    """First page of a TIFF as an array, with the pixel cap checked from the header."""
    check_ifd_chain(data, name=name)
    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tf:
            page = tf.pages[0]
            check_pixels(page.imagewidth, page.imagelength, name=name)
            check_segments(page, name=name)
            if page.predictor == 3:
                try:
                    return page.asarray()
                except ValueError as e:
                    if "imagecodecs" not in str(e):
                        raise
                    return _undo_float_predictor(tf, page, name)
            return page.asarray()
    except CalibError:
        raise
    except Exception as e:  # noqa: BLE001 - tifffile and its codecs on hostile bytes raise
        # anything (TiffFileError, ValueError, KeyError, imagecodecs.DeflateError, ...)
        raise _bad(name, code="err_tiff_unreadable", params={"detail": plain_detail(e)},
                   hint_code="hint_corrupt_export_again") from None


def depth_to_xyz(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Back-project a depth map.

    Parameters
    ----------
    depth : (H, W) float, any unit; ≤ 0 or non-finite = invalid.
    intrinsics : K and distortion of the camera that took the depth map.

    Returns
    -------
    (H, W, 3) float32 camera-frame XYZ in the depth's unit, NaN where invalid.
    """
    h, w = depth.shape
    z = depth.astype(np.float32).ravel()
    valid = np.flatnonzero(np.isfinite(z) & (z > 0))  # back-project measured pixels only
    v, u = np.divmod(valid, w)
    pix = np.stack([u, v], axis=1).astype(np.float64).reshape(-1, 1, 2)
    norm = cv2.undistortPoints(pix, intrinsics.camera_matrix,
                               np.asarray(intrinsics.distortion, np.float64)).reshape(-1, 2)
    xyz = np.full((h * w, 3), np.nan, np.float32)
    zv = z[valid]
    xyz[valid, 0] = norm[:, 0] * zv
    xyz[valid, 1] = norm[:, 1] * zv
    xyz[valid, 2] = zv
    xyz = xyz.reshape(h, w, 3)
    return xyz


def read_tiff_cloud(data: bytes, *, name: str, units: str = "mm", intrinsics=None,
                    image_shape=None) -> CloudData:
    """Depth-map or XYZ TIFF → :class:`CloudData` (see the module docstring).

    Raises
    ------
    InvalidInputError
        Unreadable file, unsupported layout/dtype, depth map without intrinsics, principal
        point outside the map, units contradicting the depth range.
    """
    check_units(units, name=name)
    arr = read_tiff_array(data, name=name)
    if arr.ndim == 3 and arr.shape[0] == 3 and arr.shape[2] != 3:
        arr = np.moveaxis(arr, 0, 2)  # planar X, Y, Z planes
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim == 3 and arr.shape[2] == 3:
        if not np.issubdtype(arr.dtype, np.floating):
            raise _bad(name, code="err_tiff_xyz_dtype", params={"dtype": str(arr.dtype)},
                       hint_code="hint_tiff_photo")
        return finish_cloud(arr, name=name, fmt="tiff-xyz", units=units, fields=("x", "y", "z"),
                            image_shape=image_shape)
    if arr.ndim != 2:
        raise _bad(name, code="err_tiff_cloud_shape",
                   params={"shape": str(arr.shape)})
    if not (np.issubdtype(arr.dtype, np.floating) or arr.dtype == np.uint16):
        raise _bad(name, code="err_tiff_depth_dtype",
                   params={"dtype": str(arr.dtype)}, hint_code="hint_tiff_8bit")
    if intrinsics is None:
        raise _bad(name, code="err_tiff_needs_intrinsics", hint_code="hint_tiff_add_camera")
    k = intrinsics_from(intrinsics, name="camera")
    h, w = arr.shape
    if not (0 <= k.cx <= w and 0 <= k.cy <= h):
        raise _bad(name, code="err_tiff_principal_point",
                   params={"cx": f"{k.cx:g}", "cy": f"{k.cy:g}", "w": str(w), "h": str(h)},
                   hint_code="hint_tiff_intrinsics_resolution")
    depth = arr.astype(np.float32)
    depth[~(np.isfinite(depth) & (depth > 0))] = np.nan
    if not np.isfinite(depth).any():
        raise _bad(name, code="err_tiff_no_valid", hint_code="hint_recapture_range")
    detected = check_units_match(depth, units, name=name)
    if units == "m":
        depth *= np.float32(1000.0)  # Z = depth·1000 before back-projection (README §2c)
    xyz = depth_to_xyz(depth, k)
    return finish_cloud(xyz, name=name, fmt="tiff-depth", units="mm", fields=("depth",),
                        image_shape=image_shape, units_detected=detected)


def write_tiff_depth(depth: np.ndarray, *, compression: str | None = None) -> bytes:
    """TIFF bytes of a one-channel depth map (dtype kept)."""
    buf = io.BytesIO()
    tifffile.imwrite(buf, np.asarray(depth), compression=compression)
    return buf.getvalue()


def write_tiff_xyz(xyz: np.ndarray, *, planar: bool = False) -> bytes:
    """TIFF bytes of an (H, W, 3) float32 XYZ image (contiguous, or planar (3, H, W))."""
    a = np.asarray(xyz, np.float32)
    buf = io.BytesIO()
    if planar:
        tifffile.imwrite(buf, np.moveaxis(a, 2, 0), photometric="minisblack",
                         planarconfig="separate")
    else:
        tifffile.imwrite(buf, a, photometric="minisblack", planarconfig="contig")
    return buf.getvalue()
