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
from .values import MAX_COORD_MM, Cloud, Point3, check_cloud, check_point3

__all__ = ["MAX_COORD_MM", "Cloud", "Point3", "Session", "Station", "Touch", "check_cloud",
           "check_image", "check_point3"]


def check_image(image, *, name: str = "image", label: dict | None = None) -> np.ndarray:
    """Validate an image: (H, W), (H, W, 1), (H, W, 3) or (H, W, 4); uint8 or uint16."""
    im, nm = np.asarray(image), label or name
    if im.ndim == 3 and im.shape[2] == 1:
        im = im[:, :, 0]
    if im.ndim not in (2, 3) or (im.ndim == 3 and im.shape[2] not in (3, 4)):
        raise InvalidInputError(
            f"{name} must be gray (H, W) or colour (H, W, 3), got shape {im.shape}",
            message_code="err_check_image_shape", params={"name": nm, "shape": str(im.shape)},
            actual_shape=list(im.shape),
        )
    if im.dtype not in (np.uint8, np.uint16):
        raise InvalidInputError(f"{name} must be 8- or 16-bit, got dtype {im.dtype}",
                                message_code="err_check_image_dtype",
                                params={"name": nm, "dtype": str(im.dtype)})
    return im


@dataclass
class Touch:
    """A circle centre touched with the TCP: base-frame mm. ``circle`` is (row, col)."""

    base: Point3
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
    """One capture: TCP (base mm), camera image and organized cloud (camera mm).

    ``tcp`` and ``cloud`` may come checked (:class:`Point3`, :class:`Cloud` made where they
    entered): then they are taken as they are; anything else is checked here.
    """

    name: str
    tcp: Point3
    cloud: Cloud
    image: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.name
        self.tcp = check_point3(self.tcp, name=f"station {n} tcp",
                                label=sentence("station_tcp", f"station {n} tcp", station=n))
        self.cloud = check_cloud(self.cloud, name=f"station {n} cloud",
                                 label=sentence("station_cloud", f"station {n} cloud", station=n))
        if self.image is not None:
            self.image = check_image(self.image, name=f"station {n} image", label=sentence(
                "station_image", f"station {n} image", station=n))
            if self.image.shape[:2] != self.cloud.shape[:2]:
                h, w = self.image.shape[:2]
                ch, cw = self.cloud.shape[:2]
                raise InvalidInputError(
                    f"station {self.name}: image is {w}×{h} but cloud is {cw}×{ch} (W×H)",
                    hint="image and organized cloud must come from the same capture",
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
        """Build a Touch from a corner letter or a (row, col), validated against the board.

        ``base``: a :class:`Point3` (taken as it is) or anything :func:`check_point3` takes."""
        if corner is not None:
            rc = self.board.corner_row_col(corner)
            return Touch(check_point3(base, name=f"touch {corner}", label=sentence(
                "touch_name", f"touch {corner}", corner=corner)), rc, corner.upper())
        if circle is None or len(circle) != 2:
            raise InvalidInputError("a touch needs 'corner' (A–D) or 'circle' [row, col]",
                                    message_code="err_touch_needs_corner")
        r, c = int(circle[0]), int(circle[1])
        self.board.index(r, c)
        return Touch(check_point3(base, name=f"touch ({r}, {c})"), (r, c), self.board.corner_name(
            self.board.index(r, c)))
