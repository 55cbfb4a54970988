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
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..errors import InvalidInputError, TooLargeError
from ._io import TIFF_MAGICS, Source, plain_detail, read_source
from .limits import MAX_PIXELS, check_pixels

Units = Literal["mm", "m"]

#: Extensions ``load_cloud`` understands, with the reader that handles each.
CLOUD_EXTENSIONS = (".npy", ".npz", ".pcd", ".ply", ".tif", ".tiff")

# Median |z| thresholds of the units check: structured-light working distances are
# 0.1–5 m, i.e. 100–5000 mm; a median below 10 declared as mm is metres, above 20 declared
# as m is millimetres. Between the two nothing is inferred.
_M_IF_BELOW = 10.0
_MM_IF_ABOVE = 20.0


@dataclass
class CloudData:
    """An organized cloud as read from a file.

    Attributes
    ----------
    xyz : (H, W, 3) float32
        Camera frame, mm, NaN = no measurement.
    intensity : (H, W) array or None
        The file's intensity channel (any dtype, as stored).
    format : str
        e.g. ``"pcd-binary_compressed"``, ``"ply-ascii"``, ``"npy"``, ``"tiff-depth"``.
    source : str
        File name shown in messages.
    units_detected : str
        ``"m"``, ``"mm"`` or ``"unknown"`` from the median |z| before conversion.
    fields : tuple of str
        Fields (PCD/PLY properties, npz keys) present in the file.
    image : (H, W, 3) uint8 BGR or (H, W) array, or None
        A colour/gray image stored with the cloud (PCD ``rgb``/``rgba``, PLY red/green/blue,
        npz ``image``).
    """

    xyz: np.ndarray
    intensity: np.ndarray | None
    format: str
    source: str
    units_detected: str
    fields: tuple[str, ...] = ()
    image: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return self.xyz.shape[:2]

    @property
    def valid_fraction(self) -> float:
        return float(np.isfinite(self.xyz[..., 2]).mean())


def check_units(units: str, *, name: str) -> str:
    """Validate a declared unit: ``"mm"`` or ``"m"``."""
    if units not in ("mm", "m"):
        raise InvalidInputError(
            f"{name}: units {units!r} are not supported",
            hint='declare "mm" or "m"',
            message_code="err_units_unsupported", params={"name": name, "units": repr(units)},
            hint_code="hint_units_mm_or_m",
            units=units,
        )
    return units


def depth_stats(z: np.ndarray) -> tuple[float, float, float]:
    """(median |z|, 1st percentile, 99th percentile) of the finite entries of ``z``.

    Computed on at most ~200k evenly strided values (a units check, not a statistic).
    """
    flat = z.ravel()
    flat = flat[:: max(1, flat.size // 200_000)]
    zf = np.abs(flat[np.isfinite(flat)]).astype(np.float64)
    if zf.size == 0:
        return (float("nan"),) * 3
    lo, med, hi = np.percentile(zf, [1, 50, 99])
    return float(med), float(lo), float(hi)


def detect_units(median_abs_z: float) -> str:
    if not np.isfinite(median_abs_z):
        return "unknown"
    if median_abs_z < _M_IF_BELOW:
        return "m"
    if median_abs_z > _MM_IF_ABOVE:
        return "mm"
    return "unknown"


def _fmt(v: float) -> str:
    return f"{v:.2f}" if abs(v) < 100 else f"{v:.0f}"


def check_units_match(z: np.ndarray, units: str, *, name: str) -> str:
    """Refuse a depth range that contradicts the declared unit; returns the detected unit.

    Raises
    ------
    InvalidInputError
        When ``units == "mm"`` but median |z| < 10, or ``units == "m"`` but median |z| > 20,
        with fields ``declared``, ``detected``, ``depth_range``.
    """
    med, lo, hi = depth_stats(z)
    detected = detect_units(med)
    if detected not in (units, "unknown"):
        word = {"m": "metres", "mm": "millimetres"}[detected]
        raise InvalidInputError(
            f"{name}: the cloud's depth range {_fmt(lo)}–{_fmt(hi)} suggests {word}, but units "
            f"'{units}' were declared: set \"units\": \"{detected}\" for this station",
            hint=f"or pass units='{detected}'; clouds are never rescaled silently",
            message_code=f"err_cloud_units_{detected}",
            params={"name": name, "lo": _fmt(lo), "hi": _fmt(hi), "declared": units},
            hint_code=f"hint_cloud_units_{detected}",
            file=name,
            declared=units,
            detected=detected,
            depth_range=[lo, hi],
        )
    return detected


def check_image_shape(shape_hw: tuple[int, int], image_shape, *, name: str) -> None:
    """Refuse a cloud whose H×W differs from the paired image's."""
    if image_shape is None:
        return
    ih, iw = int(image_shape[0]), int(image_shape[1])
    h, w = shape_hw
    if (h, w) != (ih, iw):
        raise InvalidInputError(
            f"{name}: the cloud is {w}×{h} but the image is {iw}×{ih} (W×H)",
            hint="image and organized cloud must come from the same capture, pixel for pixel",
            message_code="err_cloud_image_size",
            params={"name": name, "w": str(w), "h": str(h), "iw": str(iw), "ih": str(ih)},
            hint_code="hint_same_capture_pixels",
            file=name,
            cloud_size=[w, h],
            image_size=[iw, ih],
        )


def finish_cloud(
    xyz: np.ndarray,
    *,
    name: str,
    fmt: str,
    units: str,
    intensity: np.ndarray | None = None,
    image: np.ndarray | None = None,
    fields: tuple[str, ...] = (),
    image_shape=None,
    meta: dict | None = None,
    units_detected: str | None = None,
) -> CloudData:
    """Common tail of every reader: validate, map invalid points to NaN, convert to mm.

    Parameters
    ----------
    xyz : (H, W, 3) float array in the declared ``units``, camera frame.

    Raises
    ------
    InvalidInputError
        Wrong shape/dtype, no valid point, units contradicting the depth range, size
        different from ``image_shape``.
    """
    check_units(units, name=name)
    xyz = np.asarray(xyz)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise InvalidInputError(
            f"{name}: an organized cloud must have shape (H, W, 3), got {xyz.shape}",
            hint="save one XYZ per image pixel, same height and width as the image",
            message_code="err_cloud_shape", params={"name": name, "shape": str(xyz.shape)},
            hint_code="hint_one_xyz_per_pixel",
            file=name,
            actual_shape=list(xyz.shape),
        )
    if not np.issubdtype(xyz.dtype, np.floating):
        raise InvalidInputError(
            f"{name}: cloud coordinates must be float (float32 or float64), got {xyz.dtype}",
            hint="store XYZ as float32 millimetres (or metres with units 'm')",
            message_code="err_cloud_dtype", params={"name": name, "dtype": str(xyz.dtype)},
            hint_code="hint_cloud_float32",
            file=name,
            dtype=str(xyz.dtype),
        )
    check_pixels(xyz.shape[1], xyz.shape[0], name=name)
    xyz = np.array(xyz, dtype=np.float32, copy=True)  # own, writable, contiguous
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]  # (axis=2 reductions are slow)
    invalid = ~(np.isfinite(x) & np.isfinite(y) & np.isfinite(z)) | ((x == 0) & (y == 0) & (z == 0))
    xyz[invalid] = np.nan
    if invalid.all():
        raise InvalidInputError(
            f"{name}: the cloud has no valid point (every point is NaN, inf or (0, 0, 0))",
            hint="re-capture; check exposure and that the board is in the working range",
            message_code="err_cloud_no_valid", params={"name": name},
            hint_code="hint_recapture_exposure",
            file=name,
        )
    detected = check_units_match(xyz[..., 2], units, name=name)
    if units_detected is not None:  # the caller checked the raw data before converting
        detected = units_detected
    if units == "m":
        xyz *= np.float32(1000.0)
    check_image_shape(xyz.shape[:2], image_shape, name=name)
    for extra, label in ((intensity, "intensity"), (image, "image")):
        if extra is not None and extra.shape[:2] != xyz.shape[:2]:
            raise InvalidInputError(
                f"{name}: {label} is {extra.shape[1]}×{extra.shape[0]} but the cloud is "
                f"{xyz.shape[1]}×{xyz.shape[0]} (W×H)",
                message_code=f"err_cloud_extra_{label}_size",
                params={"name": name, "w": str(xyz.shape[1]), "h": str(xyz.shape[0]),
                        "ew": str(extra.shape[1]), "eh": str(extra.shape[0])},
                file=name,
            )
    return CloudData(
        xyz=xyz,
        intensity=intensity,
        format=fmt,
        source=name,
        units_detected=detected,
        fields=tuple(fields),
        image=image,
        meta=dict(meta or {}),
    )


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
            f"{name}: not a valid .npy file ({plain_detail(e)})",
            hint="save with numpy.save(path, xyz) — shape (H, W, 3), float32",
            message_code="err_npy_invalid", params={"name": name, "error": plain_detail(e)},
            hint_code="hint_npy_save",
            file=name,
        ) from None
    if dtype.hasobject:
        raise InvalidInputError(
            f"{name}: holds Python objects (dtype {dtype}); pickled data is never loaded",
            hint="save a plain float32 array: numpy.save(path, xyz.astype('float32'))",
            file=name,
        )
    if (not all(isinstance(d, int) and d >= 0 for d in shape) or dtype.kind not in "biuf"
            or dtype.itemsize == 0 or dtype.subdtype is not None):
        raise InvalidInputError(
            f"{name}: not a numeric array (shape {shape}, dtype {dtype.str})",
            hint="save with numpy.save(path, xyz) — shape (H, W, 3), float32",
            message_code="err_npy_not_numeric",
            params={"name": name, "shape": str(shape), "dtype": dtype.str},
            hint_code="hint_npy_save", file=name)
    n = math.prod(shape)  # Python ints: no overflow for hostile shapes
    if n > max_pixels * 4:
        raise TooLargeError(
            f"{name}: array of shape {shape} is larger than the limit of {max_pixels:,} pixels",
            hint="this is not one camera frame; crop or decimate it",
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
            f"{name}: truncated — the header promises shape {shape} ({nbytes:,} bytes) but only "
            f"{len(data):,} bytes follow",
            hint="the file was cut short (interrupted copy or upload?); export it again",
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
            f"{name}: not a valid .npz (zip) file ({plain_detail(e)})",
            hint="save with numpy.savez(path, xyz=xyz, intensity=gray)",
            message_code="err_npz_invalid", params={"name": name, "error": plain_detail(e)},
            hint_code="hint_npz_save",
            file=name,
        ) from None
    with zf:
        members = {m.filename.removesuffix(".npy"): m for m in zf.infolist()}
        if "xyz" not in members:
            raise InvalidInputError(
                f"{name}: no array named 'xyz' (found {sorted(members)})",
                hint="save with numpy.savez(path, xyz=xyz, intensity=gray)",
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
                        f"{name}: array '{key}' is corrupt ({plain_detail(e)})",
                        hint="the file was cut short or damaged; export it again",
                        message_code="err_npz_corrupt",
                        params={"name": name, "key": key, "error": plain_detail(e)},
                        hint_code="hint_cut_short_damaged",
                        file=name,
                    ) from None
    intensity = arrays.get("intensity")
    if intensity is not None and intensity.ndim != 2:
        raise InvalidInputError(
            f"{name}: 'intensity' must be (H, W), got shape {intensity.shape}", file=name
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
        f"{shown}: unknown point-cloud format {ext or '(no extension)'!r}",
        hint=f"supported: {', '.join(CLOUD_EXTENSIONS)}",
        message_code="err_cloud_unknown_format",
        params={"name": shown, "ext": repr(ext or "(no extension)")},
        hint_code="hint_supported", hint_params={"list": ", ".join(CLOUD_EXTENSIONS)},
        file=shown,
        extension=ext,
    )
