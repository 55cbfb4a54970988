"""Camera images in: PNG, BMP, JPEG (OpenCV), TIFF (tifffile); 8/16-bit, gray or colour.

Colour images are returned in OpenCV's BGR(A) channel order, whatever the file format
(TIFF stores RGB: it is swapped), so a caller can always use ``cv2.COLOR_BGR2GRAY``.
"""

from __future__ import annotations

import io
import struct

import cv2
import numpy as np

from ..errors import CalibError, InvalidInputError
from ..session import check_image
from ._io import TIFF_MAGICS, Source, plain_detail, read_source
from .limits import MAX_PIXELS, check_pixels

IMAGE_EXTENSIONS = (".png", ".bmp", ".jpg", ".jpeg", ".tif", ".tiff")


def _sniff(data: bytes) -> str:
    if data.startswith(b"\x89PNG"):
        return ".png"
    if data.startswith(b"BM"):
        return ".bmp"
    if data.startswith(b"\xff\xd8"):
        return ".jpg"
    if data[:4] in TIFF_MAGICS:
        return ".tiff"
    return ""


def _header_size(data: bytes, ext: str) -> tuple[int, int] | None:
    """(W, H) from the file header without decoding, or None when not found."""
    try:
        if ext == ".png" and data[12:16] == b"IHDR":
            return struct.unpack(">II", data[16:24])
        if ext == ".bmp" and len(data) >= 26:
            w, h = struct.unpack("<ii", data[18:26])
            return abs(w), abs(h)
        if ext in (".jpg", ".jpeg"):
            i = 2
            while i + 9 < len(data):
                if data[i] != 0xFF:
                    return None
                marker = data[i + 1]
                seglen = struct.unpack(">H", data[i + 2 : i + 4])[0]
                if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                    h, w = struct.unpack(">HH", data[i + 5 : i + 9])
                    return w, h
                i += 2 + seglen
    except struct.error:
        return None
    return None


def load_image(path_or_bytes: Source, *, name: str | None = None,
               max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """Read an image file.

    Returns
    -------
    (H, W) or (H, W, 3|4) uint8 or uint16 array; colour in BGR(A) order.

    Raises
    ------
    InvalidInputError
        Unknown extension, undecodable/truncated data, float or other unsupported pixel type.
    TooLargeError
        More than ``max_pixels`` pixels (checked from the header before decoding).
    """
    data, shown, ext = read_source(path_or_bytes, name)
    if not ext:
        ext = _sniff(data)
    if ext not in IMAGE_EXTENSIONS:
        raise InvalidInputError(
            message_code="err_image_unknown_format",
            params={"name": shown, "ext": repr(ext or "(no extension)")},
            hint_code="hint_supported", hint_params={"list": ", ".join(IMAGE_EXTENSIONS)},
            file=shown,
            extension=ext,
        )
    if ext in (".tif", ".tiff"):
        img = _read_tiff_image(data, shown, max_pixels)
    else:
        size = _header_size(data, ext)
        if size is not None:
            check_pixels(size[0], size[1], name=shown, max_pixels=max_pixels)
        try:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error:  # OpenCV asserts on some malformed buffers: same as undecodable
            img = None
        if img is None:
            raise InvalidInputError(
                message_code="err_image_decode", params={"name": shown, "fmt": ext[1:].upper()},
                hint_code="hint_image_viewer",
                file=shown,
            )
    if img.dtype not in (np.uint8, np.uint16):
        raise InvalidInputError(
            message_code="err_image_dtype", params={"name": shown, "dtype": str(img.dtype)},
            hint_code="hint_float_tiff_depth",
            file=shown,
            dtype=str(img.dtype),
        )
    return check_image(img, name=shown)


def _read_tiff_image(data: bytes, shown: str, max_pixels: int) -> np.ndarray:
    import tifffile

    from .tiff import check_ifd_chain, check_segments

    check_ifd_chain(data, name=shown)
    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tf:
            page = tf.pages[0]
            shape = page.shape
            if len(shape) >= 2:
                hw = shape[:2] if len(shape) == 2 or shape[-1] <= 4 else shape[-2:]
                check_pixels(hw[1], hw[0], name=shown, max_pixels=max_pixels)
            check_segments(page, name=shown)
            img = page.asarray()
            photometric = page.photometric
    except CalibError:
        raise
    except Exception as e:  # noqa: BLE001 - tifffile and its codecs on hostile bytes raise
        # anything (TiffFileError, ValueError, KeyError, imagecodecs.DeflateError, ...)
        raise InvalidInputError(
            message_code="err_tiff_image_read", params={"name": shown, "error": plain_detail(e)},
            hint_code="hint_corrupt_export_again",
            file=shown,
        ) from None
    if img.ndim == 3 and img.shape[0] in (3, 4) and img.shape[2] not in (3, 4):
        img = np.moveaxis(img, 0, 2)  # planar (C, H, W) → (H, W, C)
    if img.ndim == 3 and img.shape[2] in (3, 4) and photometric == tifffile.PHOTOMETRIC.RGB:
        img = img[:, :, [2, 1, 0, 3][: img.shape[2]]]  # RGB(A) → BGR(A)
    return np.ascontiguousarray(img)


def image_from_intensity(cloud_or_intensity, *, name: str = "cloud") -> np.ndarray:
    """An image for detection from a cloud's own image or intensity channel.

    Parameters
    ----------
    cloud_or_intensity : CloudData or (H, W) array
        A :class:`CloudData` (its ``image`` is used if present, else ``intensity``) or an
        intensity array.

    Returns
    -------
    (H, W) uint8/uint16 (or the cloud's BGR image). Integer intensities are kept when they fit
    8/16 bit; float intensities in [0, 1] are scaled ×255, in [0, 255] rounded to uint8, in
    [0, 65535] rounded to uint16, anything else min–max stretched to uint8. NaN → 0.

    Raises
    ------
    InvalidInputError
        When there is neither an image nor an intensity channel.
    """
    from .cloud import CloudData

    if isinstance(cloud_or_intensity, CloudData):
        name = cloud_or_intensity.source
        if cloud_or_intensity.image is not None:
            return check_image(cloud_or_intensity.image, name=f"{name} image")
        intensity = cloud_or_intensity.intensity
    else:
        intensity = cloud_or_intensity
    if intensity is None:
        raise InvalidInputError(
            message_code="err_no_image_no_intensity", params={"name": name},
            hint_code="hint_add_image",
            file=name,
        )
    a = np.asarray(intensity)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        raise InvalidInputError(message_code="err_intensity_shape",
                                params={"name": name, "shape": str(a.shape)}, file=name)
    if a.dtype in (np.uint8, np.uint16):
        return a
    f = a.astype(np.float64)
    finite = np.isfinite(f)
    if not finite.any():
        raise InvalidInputError(message_code="err_intensity_not_finite", params={"name": name},
                                file=name)
    f = np.where(finite, f, 0.0)
    lo, hi = float(f[finite].min()), float(f[finite].max())
    if lo >= 0 and hi <= 1.0 and np.issubdtype(a.dtype, np.floating):
        return np.round(f * 255).astype(np.uint8)
    if lo >= 0 and hi <= 255:
        return np.round(f).astype(np.uint8)
    if lo >= 0 and hi <= 65535:
        return np.round(f).astype(np.uint16)
    return np.round((f - lo) / max(hi - lo, 1e-12) * 255).astype(np.uint8)


def encode_png(image: np.ndarray) -> bytes:
    """Lossless PNG bytes of a uint8/uint16 gray or BGR(A) image."""
    ok, buf = cv2.imencode(".png", check_image(image))
    if not ok:  # pragma: no cover - OpenCV encodes every check_image-valid array
        raise InvalidInputError(message_code="err_png_encode")
    return buf.tobytes()
