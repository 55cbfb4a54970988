"""Organized point clouds in, :class:`CloudData` out: the ``load_cloud`` dispatcher, npy/npz.

An organized cloud holds one XYZ per image pixel: ``xyz[v, u]`` is the point seen by pixel
(u, v), in the camera frame, millimetres, NaN for pixels without a measurement. Every reader
ends in :func:`finish_cloud`, which maps the invalid encodings (NaN, ±inf, (0, 0, 0)) to NaN,
checks the declared units against the depth range and converts metres to millimetres.
"""

from __future__ import annotations

import io
import math
import struct
import tokenize
import zipfile
import zlib

import numpy as np

from ..errors import InvalidInputError, TooLargeError
from ._io import TIFF_MAGICS, Source, plain_detail, read_source
from .cloud import (  # noqa: F401  (re-exported: the readers' common tail lives there)
    CloudData,
    Units,
    check_image_shape,
    check_units,
    check_units_match,
    depth_stats,
    detect_units,
    finish_cloud,
)
from .limits import MAX_PIXELS

#: Extensions ``load_cloud`` understands, with the reader that handles each.
CLOUD_EXTENSIONS = (".npy", ".npz", ".pcd", ".ply", ".tif", ".tiff")

# --------------------------------------------------------------------------- npy / npz


def read_npy_stream(fp, *, name: str, max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """Read one ``.npy`` from a stream, checking its header before allocating.

    ``allow_pickle`` is never used: object arrays are refused.
    """
    try:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
    except (ValueError, OSError, SyntaxError, TypeError, KeyError, EOFError, RecursionError,
            tokenize.TokenError) as e:  # numpy parses the header with ast/tokenize
        raise InvalidInputError(
            message_code="err_npy_invalid", params={"name": name, "error": plain_detail(e)},
            hint_code="hint_npy_save",
            file=name,
        ) from None
    if dtype.hasobject:
        raise InvalidInputError(
            message_code="err_npy_objects", params={"name": name, "dtype": str(dtype)},
            hint_code="hint_npy_objects", file=name,
        )
    if (not all(isinstance(d, int) and d >= 0 for d in shape) or dtype.kind not in "biuf"
            or dtype.itemsize == 0 or dtype.subdtype is not None):
        raise InvalidInputError(
            message_code="err_npy_not_numeric",
            params={"name": name, "shape": str(shape), "dtype": dtype.str},
            hint_code="hint_npy_save", file=name)
    n = math.prod(shape)  # Python ints: no overflow for hostile shapes
    if n > max_pixels * 4:
        raise TooLargeError(
            message_code="err_npy_too_large",
            params={"name": name, "shape": str(shape), "max_pixels": f"{max_pixels:,}"},
            hint_code="hint_not_one_frame",
            file=name,
            actual_shape=list(shape),
        )
    nbytes = n * dtype.itemsize
    data = fp.read(nbytes)
    if len(data) < nbytes:
        raise InvalidInputError(
            message_code="err_npy_truncated",
            params={"name": name, "shape": str(shape), "expected": f"{nbytes:,}",
                    "actual": f"{len(data):,}"},
            hint_code="hint_cut_short_upload",
            file=name,
            expected_bytes=nbytes,
            actual_bytes=len(data),
        )
    arr = np.frombuffer(data, dtype=dtype, count=n)
    return arr.reshape(shape, order="F" if fortran else "C")


def read_npy(data: bytes, *, name: str, units: str = "mm", image_shape=None) -> CloudData:
    """``.npy`` holding an (H, W, 3) float array."""
    xyz = read_npy_stream(io.BytesIO(data), name=name)
    return finish_cloud(xyz, name=name, fmt="npy", units=units, fields=("xyz",),
                        image_shape=image_shape)


#: what zipfile raises on a damaged archive (bad offsets: ValueError "negative seek"; an
#: unknown method: NotImplementedError; encryption: RuntimeError)
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError,
               NotImplementedError, RuntimeError, struct.error)


def read_npz(data: bytes, *, name: str, units: str = "mm", image_shape=None) -> CloudData:
    """``.npz`` with key ``xyz`` (H, W, 3) and optional ``intensity`` (H, W), ``image``."""
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except _ZIP_ERRORS as e:
        raise InvalidInputError(
            message_code="err_npz_invalid", params={"name": name, "error": plain_detail(e)},
            hint_code="hint_npz_save",
            file=name,
        ) from None
    with zf:
        members = {m.filename.removesuffix(".npy"): m for m in zf.infolist()}
        if "xyz" not in members:
            raise InvalidInputError(
                message_code="err_npz_no_xyz",
                params={"name": name, "keys": str(sorted(members))},
                hint_code="hint_npz_save",
                file=name,
                keys=sorted(members),
            )
        arrays = {}
        for key in ("xyz", "intensity", "image"):
            if key in members:
                try:
                    with zf.open(members[key]) as fp:
                        arrays[key] = read_npy_stream(fp, name=f"{name}[{key}]")
                except _ZIP_ERRORS as e:
                    raise InvalidInputError(
                        message_code="err_npz_corrupt",
                        params={"name": name, "key": key, "error": plain_detail(e)},
                        hint_code="hint_cut_short_damaged",
                        file=name,
                    ) from None
    intensity = arrays.get("intensity")
    if intensity is not None and intensity.ndim != 2:
        raise InvalidInputError(
            message_code="err_intensity_shape",
            params={"name": name, "shape": str(intensity.shape)}, file=name,
        )
    return finish_cloud(
        arrays["xyz"],
        name=name,
        fmt="npz",
        units=units,
        intensity=intensity,
        image=arrays.get("image"),
        fields=tuple(sorted(members)),
        image_shape=image_shape,
    )


def write_npy(xyz: np.ndarray) -> bytes:
    """``.npy`` bytes of an (H, W, 3) float32 cloud."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(xyz, dtype=np.float32), allow_pickle=False)
    return buf.getvalue()


def write_npz(xyz: np.ndarray, intensity: np.ndarray | None = None, *,
              compressed: bool = False) -> bytes:
    """``.npz`` bytes with ``xyz`` (float32) and, if given, ``intensity``."""
    arrays = {"xyz": np.asarray(xyz, dtype=np.float32)}
    if intensity is not None:
        arrays["intensity"] = np.asarray(intensity)
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, allow_pickle=False, **arrays)
    return buf.getvalue()


# --------------------------------------------------------------------------- dispatcher


def _sniff(data: bytes) -> str:
    head = data[:16]
    if head.startswith(b"\x93NUMPY"):
        return ".npy"
    if head.startswith(b"PK"):
        return ".npz"
    if head.startswith(b"ply"):
        return ".ply"
    if head[:4] in TIFF_MAGICS:
        return ".tiff"
    text = data[:256].lstrip()
    if text.startswith(b"#") or text.startswith(b"VERSION") or text.startswith(b"FIELDS"):
        return ".pcd"
    return ""


def load_cloud(
    path_or_bytes: Source,
    *,
    name: str | None = None,
    units: Units = "mm",
    intrinsics=None,
    image_shape: tuple[int, int] | None = None,
) -> CloudData:
    """Read an organized point cloud file.

    Parameters
    ----------
    path_or_bytes : path or bytes
        ``.npy``, ``.npz``, ``.pcd`` (ascii/binary/binary_compressed), ``.ply``
        (ascii/binary LE/BE), ``.tif``/``.tiff`` (depth map + ``intrinsics``, or 3-channel XYZ).
    name : str, optional
        File name used for the format (its extension) and in messages; needed for bytes
        unless the content is recognisable.
    units : {"mm", "m"}
        Units the file is in; metres are converted to mm. A depth range contradicting the
        declared unit is refused, never rescaled.
    intrinsics : Intrinsics or dict, optional
        fx, fy, cx, cy (px) and distortion (k1 k2 p1 p2 k3): needed for depth-map TIFFs.
    image_shape : (H, W), optional
        Size of the paired image: checked against the cloud; organizes a PLY without size
        comments.

    Returns
    -------
    CloudData
        ``xyz`` (H, W, 3) float32 camera-frame mm, NaN = invalid.

    Raises
    ------
    InvalidInputError
        Unknown extension, malformed or truncated file, unorganized cloud, wrong units, …
    TooLargeError
        A header promising more than :data:`limits.MAX_PIXELS` points.
    """
    data, shown, ext = read_source(path_or_bytes, name)
    check_units(units, name=shown)
    if not ext:
        ext = _sniff(data)
    if ext == ".npy":
        return read_npy(data, name=shown, units=units, image_shape=image_shape)
    if ext == ".npz":
        return read_npz(data, name=shown, units=units, image_shape=image_shape)
    if ext == ".pcd":
        from .pcd import read_pcd

        return read_pcd(data, name=shown, units=units, image_shape=image_shape)
    if ext == ".ply":
        from .ply import read_ply

        return read_ply(data, name=shown, units=units, image_shape=image_shape)
    if ext in (".tif", ".tiff"):
        from .tiff import read_tiff_cloud

        return read_tiff_cloud(
            data, name=shown, units=units, intrinsics=intrinsics, image_shape=image_shape
        )
    raise InvalidInputError(
        message_code="err_cloud_unknown_format",
        params={"name": shown, "ext": repr(ext or "(no extension)")},
        hint_code="hint_supported", hint_params={"list": ", ".join(CLOUD_EXTENSIONS)},
        file=shown,
        extension=ext,
    )
