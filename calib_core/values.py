"""Checked values: a point or a cloud validated once where it enters, trusted after.

A :class:`Point3` (a touch's base, a TCP: 3 finite real numbers within ±``MAX_COORD_MM``, mm)
and a :class:`Cloud` (an organized (H, W, 3) float32 cloud, camera frame, mm, NaN = no
measurement, at least one valid point) are read-only ``numpy`` arrays made only by
:func:`check_point3` / :func:`check_cloud` or by the file readers
(:func:`calib_core.formats.cloud.finish_cloud`). Where data enters (the HTTP models, the file
readers, the CLI's bundle) the value is made once; ``Station``, ``make_touch``, the analysis
worker and the lift accept it as it is (the check functions return a checked value unchanged).

Anything numpy derives from a checked value (a slice, a copy, an arithmetic result) is no
longer checked: it is a plain array (ufuncs, indexing) or carries ``checked=False``, so the next
check function validates it again. The persisted form (the store's JSON lists and ``.npy``
blobs, written after the check) comes back through :meth:`Point3.restore` /
:meth:`Cloud.restore`, which do not check again.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InvalidInputError

__all__ = ["MAX_COORD_MM", "Cloud", "Point3", "check_cloud", "check_point3", "cloud_of_reader"]

#: Largest coordinate accepted anywhere (touches, TCPs, cloud points), mm: a gantry spans
#: metres, not kilometres. Beyond it a value is a mistake (metres typed as µm, a hostile
#: 1e308), and its squares overflow to inf inside the SVDs, where LAPACK can spin for ever.
MAX_COORD_MM = 1e6


class _Checked(np.ndarray):
    """A read-only array made by a check; derived arrays are plain or unchecked."""

    checked: bool = False

    @classmethod
    def _make(cls, a: np.ndarray):
        out = np.asarray(a).view(cls)
        out.flags.writeable = False
        out.checked = True
        return out

    def __array_finalize__(self, obj) -> None:
        self.checked = False  # a view, a copy, a reshape: checked again where it enters

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        inputs = tuple(x.view(np.ndarray) if isinstance(x, _Checked) else x for x in inputs)
        if "out" in kwargs:
            kwargs["out"] = tuple(x.view(np.ndarray) if isinstance(x, _Checked) else x
                                  for x in kwargs["out"])
        return getattr(ufunc, method)(*inputs, **kwargs)

    def __getitem__(self, key):
        return self.view(np.ndarray)[key]

    def __reduce__(self):  # pickled to the analysis worker: stays checked, not re-checked
        plain = self.view(np.ndarray)  # pickled as its own bytes, unpickled as a new array
        return (type(self)._make, (plain,)) if self.checked else (np.asarray, (plain,))

    @classmethod
    def trusted(cls, value: Any) -> bool:
        """Whether ``value`` is a value of this type made by its check (not derived)."""
        return isinstance(value, cls) and value.checked


class Point3(_Checked):
    """A point, (3,) float64 mm: finite real numbers within ±``MAX_COORD_MM``.

    Made by :func:`check_point3` (or :meth:`restore` for what the store wrote after it).
    """

    @classmethod
    def restore(cls, value) -> Point3:
        """A point persisted after its check (the store's JSON list): not checked again."""
        return value if cls.trusted(value) else cls._make(np.array(value, dtype=float))

    def to_list(self) -> list[float]:
        return [float(v) for v in self]


class Cloud(_Checked):
    """An organized cloud, (H, W, 3) float32, camera frame mm, NaN = no measurement.

    Points beyond ±``MAX_COORD_MM`` (or ±inf) are NaN; at least one point is valid. Made by
    :func:`check_cloud` or a file reader (``finish_cloud``), or :meth:`restore` for the
    store's blob written after the check.
    """

    @classmethod
    def restore(cls, value) -> Cloud:
        """A cloud persisted after its check (the store's ``.npy`` blob): not checked again."""
        return value if cls.trusted(value) else cls._make(np.asarray(value, dtype=np.float32))


def _real_number(v) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_)


def check_point3(value, *, name: str, label: dict | None = None) -> Point3:
    """The :class:`Point3` of a 3-vector of finite real numbers within ±``MAX_COORD_MM`` (mm).

    A :class:`Point3` made by this check is returned as it is. Booleans and strings are not
    numbers here. ``label`` (here and in check_cloud/check_image): ``name`` as a sentence, for
    translation.

    Raises
    ------
    InvalidInputError
        Not three numbers (``err_point3``), not finite (``err_point3_finite``), beyond the
        range (``err_point3_range``); the message names ``name``.
    """
    if Point3.trusted(value):
        return value
    return _validate_point3(value, name, label)


def _validate_point3(value, name: str, label: dict | None) -> Point3:
    """The one validation of a point (tests count its calls: once per entry)."""
    nm = label or name
    shown = repr(value) if len(repr(value)) <= 80 else repr(value)[:79] + "…"
    numbers = value
    if isinstance(value, list | tuple) and not all(_real_number(v) for v in value):
        numbers = None  # true/false and "1" are not coordinates
    if isinstance(value, np.ndarray) and value.dtype.kind not in "iuf":
        numbers = None
    try:
        if numbers is None:
            raise TypeError
        p = np.array(numbers, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(
            field=name,
            message_code="err_point3", params={"name": nm, "value": shown},
            hint_code="hint_point3", hint_params={"name": nm},
        ) from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InvalidInputError(
            field=name,
            message_code="err_point3_finite", params={"name": nm, "value": shown},
            hint_code="hint_point3", hint_params={"name": nm},
        )
    if np.abs(p).max() > MAX_COORD_MM:
        raise InvalidInputError(
            field=name, message_code="err_point3_range",
            params={"name": nm, "max": f"{MAX_COORD_MM:,.0f}",
                    "value": str([float(v) for v in p])}, hint_code="hint_point3_range")
    return Point3._make(p)


def check_cloud(cloud, *, name: str = "cloud", label: dict | None = None) -> Cloud:
    """The :class:`Cloud` of an organized (H, W, 3) float array, camera frame mm.

    A :class:`Cloud` made by a check or a reader is returned as it is. Otherwise the result is
    float32, with points beyond ±``MAX_COORD_MM`` (or ±inf) set to NaN (the input is never
    modified).

    Raises
    ------
    InvalidInputError
        Wrong shape (``actual_shape``), not float, no valid point.
    """
    if Cloud.trusted(cloud):
        return cloud
    c, nm = np.asarray(cloud), label or name
    if c.ndim != 3 or c.shape[2] != 3:
        raise InvalidInputError(
            message_code="err_check_cloud_shape", params={"name": nm, "shape": str(c.shape)},
            hint_code="hint_one_xyz_per_pixel_short",
            actual_shape=list(c.shape),
        )
    if not np.issubdtype(c.dtype, np.floating):
        raise InvalidInputError(message_code="err_check_cloud_dtype",
                                params={"name": nm, "dtype": str(c.dtype)})
    return _validate_cloud(c.astype(np.float32, copy=False), name, label)


def cloud_of_reader(xyz: np.ndarray, *, name: str) -> Cloud:
    """The :class:`Cloud` of a file reader's (H, W, 3) float32 mm array, whose shape, dtype
    and units the reader checked (``finish_cloud``): the rest of the one validation."""
    return _validate_cloud(xyz, name, None)


def _validate_cloud(c: np.ndarray, name: str, label: dict | None) -> Cloud:
    """The one validation of a cloud's points, (H, W, 3) float32 (tests count its calls):
    far points to NaN, at least one valid point. Never modifies ``c``."""
    with np.errstate(invalid="ignore"):
        far = (np.abs(c) > MAX_COORD_MM).any(axis=2)
    if far.any():  # sensor sentinels or garbage: invalid, like NaN (and no overflow later)
        c = c.copy()
        c[far] = np.nan
    if not np.isfinite(c).all(axis=2).any():
        raise InvalidInputError(message_code="err_check_cloud_all_nan",
                                params={"name": label or name}, hint_code="hint_recapture")
    return Cloud._make(c)
