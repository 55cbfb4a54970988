"""In-memory calibration session: board, touches and stations (what a bundle holds).

Frames and units: ``Touch.base`` is the touched circle centre in the base frame (mm);
``Station.tcp`` is the TCP in the base frame (mm) when the capture was taken;
``Station.cloud`` is the organized cloud in the camera frame, (H, W, 3) float32 mm, NaN = invalid;
``Station.image`` is (H, W) or (H, W, 3), uint8 or uint16, same H×W as the cloud.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .board import Board
from .errors import InvalidInputError
from .messages import sentence

#: Largest coordinate accepted anywhere (touches, TCPs, cloud points), mm: a gantry spans
#: metres, not kilometres. Beyond it a value is a mistake (metres typed as µm, a hostile
#: 1e308), and its squares overflow to inf inside the SVDs, where LAPACK can spin for ever.
MAX_COORD_MM = 1e6


def _real_number(v) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_)


def check_point3(value, *, name: str, label: dict | None = None) -> np.ndarray:
    """Coerce a 3-vector of finite floats within ±``MAX_COORD_MM`` (mm); raises
    InvalidInputError naming ``name``. Booleans and strings are not numbers here.

    ``label`` (here and in check_cloud/check_image): ``name`` as a sentence, for translation.
    """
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
        p = np.asarray(numbers, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(
            field=name,
            message_code="err_point3", params={"name": nm, "value": shown},
        ) from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InvalidInputError(
            field=name,
            message_code="err_point3_finite", params={"name": nm, "value": shown},
        )
    if np.abs(p).max() > MAX_COORD_MM:
        raise InvalidInputError(
            field=name, message_code="err_point3_range",
            params={"name": nm, "max": f"{MAX_COORD_MM:,.0f}",
                    "value": str([float(v) for v in p])}, hint_code="hint_point3_range")
    return p


def check_cloud(cloud, *, name: str = "cloud", label: dict | None = None) -> np.ndarray:
    """Validate an organized cloud: (H, W, 3) float, camera frame mm. Returns float32, with
    points beyond ±``MAX_COORD_MM`` (or ±inf) set to NaN (invalid)."""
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
    c = c.astype(np.float32, copy=False)
    with np.errstate(invalid="ignore"):
        far = (np.abs(c) > MAX_COORD_MM).any(axis=2)
    if far.any():  # sensor sentinels or garbage: invalid, like NaN (and no overflow later)
        c = c.copy()
        c[far] = np.nan
    if not np.isfinite(c).all(axis=2).any():
        raise InvalidInputError(message_code="err_check_cloud_all_nan", params={"name": nm},
                                hint_code="hint_recapture")
    return c


def check_image(image, *, name: str = "image", label: dict | None = None) -> np.ndarray:
    """Validate an image: (H, W), (H, W, 1), (H, W, 3) or (H, W, 4); uint8 or uint16."""
    im, nm = np.asarray(image), label or name
    if im.ndim == 3 and im.shape[2] == 1:
        im = im[:, :, 0]
    if im.ndim not in (2, 3) or (im.ndim == 3 and im.shape[2] not in (3, 4)):
        raise InvalidInputError(
            message_code="err_check_image_shape", params={"name": nm, "shape": str(im.shape)},
            actual_shape=list(im.shape),
        )
    if im.dtype not in (np.uint8, np.uint16):
        raise InvalidInputError(message_code="err_check_image_dtype",
                                params={"name": nm, "dtype": str(im.dtype)})
    return im


@dataclass
class Touch:
    """A circle centre touched with the TCP: base-frame mm. ``circle`` is (row, col)."""

    base: np.ndarray
    circle: tuple[int, int]
    corner: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"base": [float(v) for v in self.base]}
        if self.corner:
            d["corner"] = self.corner
        else:
            d["circle"] = list(self.circle)
        return d


@dataclass
class Station:
    """One capture: TCP (base mm), camera image and organized cloud (camera mm)."""

    name: str
    tcp: np.ndarray
    cloud: np.ndarray
    image: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.name
        self.tcp = check_point3(self.tcp, name=f"station {n} tcp",
                                label=sentence("station_tcp", station=n))
        self.cloud = check_cloud(self.cloud, name=f"station {n} cloud",
                                 label=sentence("station_cloud", station=n))
        if self.image is not None:
            self.image = check_image(self.image, name=f"station {n} image", label=sentence(
                "station_image", station=n))
            if self.image.shape[:2] != self.cloud.shape[:2]:
                h, w = self.image.shape[:2]
                ch, cw = self.cloud.shape[:2]
                raise InvalidInputError(
                    message_code="err_station_image_size",
                    params={"station": self.name, "w": str(w), "h": str(h), "cw": str(cw),
                            "ch": str(ch)},
                    hint_code="hint_same_capture",
                    station=self.name,
                )


@dataclass
class Session:
    """A calibration session: board, calibration touches/stations, optional verification."""

    board: Board = field(default_factory=Board)
    touches: list[Touch] = field(default_factory=list)
    stations: list[Station] = field(default_factory=list)
    verification_touches: list[Touch] = field(default_factory=list)
    verification_stations: list[Station] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    def make_touch(self, base, *, corner: str | None = None, circle=None) -> Touch:
        """Build a Touch from a corner letter or a (row, col), validated against the board."""
        if corner is not None:
            rc = self.board.corner_row_col(corner)
            return Touch(check_point3(base, name=f"touch {corner}", label=sentence(
                "touch_name", corner=corner)), rc, corner.upper())
        if circle is None or len(circle) != 2:
            raise InvalidInputError(message_code="err_touch_needs_corner")
        r, c = int(circle[0]), int(circle[1])
        self.board.index(r, c)
        return Touch(check_point3(base, name=f"touch ({r}, {c})"), (r, c), self.board.corner_name(
            self.board.index(r, c)))
