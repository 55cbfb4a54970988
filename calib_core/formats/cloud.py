"""The organized cloud as read (:class:`CloudData`) and the common tail of every reader.

Every reader (npy/npz in :mod:`.clouds`, :mod:`.pcd`, :mod:`.ply`, :mod:`.tiff`) ends in
:func:`finish_cloud`, which maps the invalid encodings (NaN, ±inf, (0, 0, 0)) to NaN, checks the
declared units against the depth range and converts metres to millimetres. Its own module so
the readers and the ``load_cloud`` dispatcher that imports them do not import each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..errors import InvalidInputError
from ..values import Cloud, cloud_of_reader
from .limits import check_pixels

Units = Literal["mm", "m"]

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
    xyz : Cloud, (H, W, 3) float32
        Camera frame, mm, NaN = no measurement (checked here once: ``Station`` takes it as
        it is).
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

    xyz: Cloud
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
    """Common tail of every reader: validate, map invalid points to NaN, convert to mm; the
    result's ``xyz`` is the checked :class:`~calib_core.values.Cloud`.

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
        xyz=cloud_of_reader(xyz, name=name),
        intensity=intensity,
        format=fmt,
        source=name,
        units_detected=detected,
        fields=tuple(fields),
        image=image,
        meta=dict(meta or {}),
    )
