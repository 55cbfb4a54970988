"""Pinhole intrinsics (OpenCV model) used to turn a depth map into an organized XYZ cloud."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InvalidInputError
from ..messages import sentence
from ._io import plain_detail

#: Distortion vector lengths OpenCV accepts: (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [τx τy]]]]).
DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)
CAMERA_KEYS = ("fx", "fy", "cx", "cy", "distortion", "width", "height")


@dataclass(frozen=True)
class Intrinsics:
    """fx, fy, cx, cy in pixels; ``distortion`` = (k1, k2, p1, p2, k3, ...) as OpenCV orders it."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = field(default_factory=tuple)

    @property
    def camera_matrix(self) -> np.ndarray:
        """3×3 K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], float)

    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "distortion": list(self.distortion)}


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)


def intrinsics_problems(d, path: str = "camera") -> list[tuple[str, dict]]:
    """Every problem of a camera dict as ``(json_path, sentence)`` (a catalog sentence
    ``{code, params, message}``, :func:`calib_core.messages.sentence`); empty when valid."""
    if not isinstance(d, dict):
        return [(path, sentence("camera_not_object", value=repr(d)))]
    out = []
    for key in sorted(set(d) - set(CAMERA_KEYS)):
        out.append((f"{path}.{key}", sentence("camera_unknown_key", allowed=list(CAMERA_KEYS))))
    for key in ("fx", "fy", "cx", "cy"):
        if key not in d:
            out.append((f"{path}.{key}", sentence("camera_missing")))
        elif not _number(d[key]) or (key in ("fx", "fy") and d[key] <= 0):
            code = "camera_positive" if key in ("fx", "fy") else "camera_number"
            out.append((f"{path}.{key}", sentence(code, value=repr(d[key]))))
    dist = d.get("distortion", [])
    if not isinstance(dist, list) or not all(_number(v) for v in dist):
        out.append((f"{path}.distortion", sentence("camera_distortion_list", value=repr(dist))))
    elif len(dist) not in DISTORTION_LENGTHS:
        out.append((f"{path}.distortion",
                    sentence("camera_distortion_length", lengths=str(DISTORTION_LENGTHS),
                             n=str(len(dist)))))
    for key in ("width", "height"):
        if key in d and not (isinstance(d[key], int) and not isinstance(d[key], bool)
                             and d[key] > 0):
            out.append((f"{path}.{key}", sentence("camera_positive_int", value=repr(d[key]))))
    return out


def intrinsics_from(value, *, name: str = "camera") -> Intrinsics:
    """Coerce an :class:`Intrinsics`, a camera dict or a 3×3 K to :class:`Intrinsics`.

    Raises
    ------
    InvalidInputError
        Listing every problem of the dict.
    """
    if isinstance(value, Intrinsics):
        return value
    if isinstance(value, np.ndarray) and value.shape == (3, 3):
        return Intrinsics(float(value[0, 0]), float(value[1, 1]), float(value[0, 2]),
                          float(value[1, 2]))
    problems = intrinsics_problems(value, name)
    if problems:
        raise InvalidInputError(
            message_code="err_camera_invalid",
            params={"problems": [sentence("camera_problem_at", path=p, problem=m)
                                 for p, m in problems]},
            hint_code="hint_camera_dict",
            problems=[{"path": p, **m} for p, m in problems],
        )
    return Intrinsics(float(value["fx"]), float(value["fy"]), float(value["cx"]),
                      float(value["cy"]), tuple(float(v) for v in value.get("distortion", [])))


def read_param_txt(path_or_text, *, name: str | None = None) -> Intrinsics:
    """Open3DV/Xema ``param.txt``: 3×3 K row-major, then 5 distortion numbers (k1 k2 p1 p2 k3).

    Further numbers (a second camera, stereo R/T) are ignored. ``name`` is the file name the
    errors show (default: the path's name; "param.txt" for text).

    Raises
    ------
    InvalidInputError
        When the file holds something other than numbers, or fewer than 14 (the error names
        the file).
    """
    is_path = isinstance(path_or_text, Path) or (
        isinstance(path_or_text, str) and "\n" not in path_or_text
    )
    text = Path(path_or_text).read_text() if is_path else str(path_or_text)
    shown = name or (Path(path_or_text).name if is_path else "param.txt")
    try:
        v = [float(t) for t in text.split()]
    except ValueError as e:
        raise InvalidInputError(message_code="err_param_txt_numbers",
                                params={"file": shown, "detail": plain_detail(e)},
                                file=shown) from None
    if len(v) < 14:
        raise InvalidInputError(message_code="err_param_txt_count",
                                params={"file": shown, "n": str(len(v))}, file=shown)
    k = np.array(v[:9]).reshape(3, 3)
    return Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                      tuple(v[9:14]))
