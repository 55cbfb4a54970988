"""Asymmetric circle-grid board: (row, col) → board-frame millimetres, corner names, outline.

Board frame: origin at circle A = (row 0, col 0), x along a row (increasing col), y along
increasing row, z out of the printed face (right-handed). OpenCV layout: pattern size
``(cols, rows)``, centre (r, c) at ``((2c + r mod 2)·spacing, r·spacing, 0)``, point index
``r·cols + c`` (the order ``cv2.findCirclesGrid`` returns). :meth:`Board.drawing_geometry`
is everything a client needs to draw the board (the wizard has no copy of these formulas).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal, get_args

import numpy as np

from .errors import InvalidInputError

Polarity = Literal["dark_on_light", "light_on_dark"]
POLARITIES: tuple[str, ...] = get_args(Polarity)
CORNER_NAMES = ("A", "B", "C", "D")


@dataclass(frozen=True)
class Board:
    """Printed board geometry. ``spacing_mm`` is the row pitch (half the in-row pitch)."""

    cols: int = 4
    rows: int = 11
    spacing_mm: float = 12.0
    diameter_mm: float = 9.0
    polarity: Polarity = "dark_on_light"
    pattern: Literal["asymmetric_circles"] = "asymmetric_circles"

    def __post_init__(self) -> None:
        check_board(self)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV ``patternSize`` = (points per row, rows)."""
        return (self.cols, self.rows)

    @property
    def count(self) -> int:
        return self.cols * self.rows

    @property
    def neighbour_distance_mm(self) -> float:
        """Distance between neighbouring circles in one row (2 × spacing)."""
        return 2.0 * self.spacing_mm

    def index(self, row: int, col: int) -> int:
        """Point index of circle (row, col); raises for circles not on the board."""
        if not (0 <= row < self.rows and 0 <= col < self.cols):
            raise InvalidInputError(
                row=row,
                col=col,
                message_code="err_circle_off_board",
                params={"row": str(row), "col": str(col), "rows": str(self.rows),
                        "cols": str(self.cols)},
                hint_code="hint_circle_range",
                hint_params={"max_row": str(self.rows - 1), "max_col": str(self.cols - 1)},
            )
        return row * self.cols + col

    def row_col(self, index: int) -> tuple[int, int]:
        return divmod(int(index), self.cols)

    def corner_row_col(self, corner: str) -> tuple[int, int]:
        """A=(0,0), B=(0,cols-1), C=(rows-1,0), D=(rows-1,cols-1)."""
        table = {
            "A": (0, 0),
            "B": (0, self.cols - 1),
            "C": (self.rows - 1, 0),
            "D": (self.rows - 1, self.cols - 1),
        }
        key = str(corner).upper()
        if key not in table:
            raise InvalidInputError(
                corner=corner,
                message_code="err_unknown_corner", params={"corner": repr(corner)},
                hint_code="hint_corners",
            )
        return table[key]

    def corner_index(self, corner: str) -> int:
        return self.index(*self.corner_row_col(corner))

    def corner_name(self, index: int) -> str | None:
        """The corner letter of a point index, or None for an inner circle."""
        for name in CORNER_NAMES:
            if self.corner_index(name) == index:
                return name
        return None

    def points_mm(self) -> np.ndarray:
        """All centres in the board frame, (rows·cols, 3) mm, in point-index order."""
        r, c = np.divmod(np.arange(self.count), self.cols)
        return np.stack(
            [(2 * c + r % 2) * self.spacing_mm, r * self.spacing_mm, np.zeros(self.count)], axis=1
        ).astype(float)

    def extent_mm(self) -> tuple[float, float]:
        """Width (x) and height (y) of the circles' bounding box including the circles, mm."""
        p = self.points_mm()
        return (
            float(p[:, 0].max() - p[:, 0].min() + self.diameter_mm),
            float(p[:, 1].max() - p[:, 1].min() + self.diameter_mm),
        )

    @property
    def quiet_zone_mm(self) -> float:
        """Blank margin between the circles' edge and the printed outline (one spacing), mm."""
        return self.spacing_mm

    def outline_mm(self) -> tuple[float, float, float, float]:
        """The printed sheet's outline (cut line) in the board frame: x_min, y_min, x_max,
        y_max, mm: the circles' bounding box plus the quiet zone (calib_core/board_print.py)."""
        p = self.points_mm()
        m = self.diameter_mm / 2.0 + self.quiet_zone_mm
        return (float(p[:, 0].min() - m), float(p[:, 1].min() - m),
                float(p[:, 0].max() + m), float(p[:, 1].max() + m))

    def drawing_geometry(self) -> dict:
        """What a client draws, in board-frame mm (x along a row, y along the rows, seen from
        the printed face with z towards the viewer; origin = circle A's centre):
        ``centres_mm`` [[x, y], ...] in point-index order (the detector's, r·cols + c),
        ``diameter_mm``, ``corners`` [{name, index, row, col, centre_mm}] in A–D order,
        ``outline_mm`` {x_min, y_min, x_max, y_max} and ``polarity`` (which of dots and sheet is
        dark). The solve, the detector and the print use these same numbers."""
        p = self.points_mm()
        x0, y0, x1, y1 = self.outline_mm()
        corners = []
        for name in CORNER_NAMES:
            row, col = self.corner_row_col(name)
            i = self.index(row, col)
            corners.append({"name": name, "index": i, "row": row, "col": col,
                            "centre_mm": [float(p[i, 0]), float(p[i, 1])]})
        return {
            "centres_mm": [[float(x), float(y)] for x, y in p[:, :2]],
            "diameter_mm": float(self.diameter_mm),
            "corners": corners,
            "outline_mm": {"x_min": x0, "y_min": y0, "x_max": x1, "y_max": y1},
            "polarity": self.polarity,
        }

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Board:
        allowed = {"cols", "rows", "spacing_mm", "diameter_mm", "polarity", "pattern"}
        unknown = set(d) - allowed
        if unknown:
            raise InvalidInputError(
                message_code="err_board_unknown_fields", params={"fields": str(sorted(unknown))},
                hint_code="hint_board_allowed", hint_params={"allowed": str(sorted(allowed))},
            )
        return cls(**d)


def check_board(board: Board) -> Board:
    """Validate board parameters; raises InvalidInputError naming the bad field."""
    if board.pattern != "asymmetric_circles":
        raise InvalidInputError(
            field="pattern", message_code="err_board_pattern",
            params={"pattern": repr(board.pattern)}, hint_code="hint_board_pattern",
        )
    for name in ("cols", "rows"):
        v = getattr(board, name)
        if not isinstance(v, int) or isinstance(v, bool) or v < 2 or v > 64:
            raise InvalidInputError(
                field=name,
                message_code="err_board_count", params={"name": name, "value": repr(v)},
            )
    for name in ("spacing_mm", "diameter_mm"):
        v = getattr(board, name)
        if not isinstance(v, int | float) or not np.isfinite(v) or v <= 0 or v > 1000:
            raise InvalidInputError(field=name,
                                    message_code="err_board_length",
                                    params={"name": name, "value": repr(v)})
    # neighbours along the diagonal are spacing·√2 apart: circles must not touch
    if board.diameter_mm >= board.spacing_mm * np.sqrt(2):
        raise InvalidInputError(
            field="diameter_mm", message_code="err_board_overlap",
            params={"diameter": str(board.diameter_mm), "spacing": str(board.spacing_mm)},
            hint_code="hint_board_overlap",
        )
    if board.polarity not in POLARITIES:
        raise InvalidInputError(
            field="polarity", message_code="err_board_polarity",
            params={"polarity": repr(board.polarity)}, hint_code="hint_board_polarity",
        )
    return board
