"""Synthetic fixtures of the format tests (seeded)."""

from __future__ import annotations

import numpy as np
import pytest

from calib_core.board import Board
from calib_core.session import Session, Station


def synthetic_cloud(rng: np.random.Generator, h: int = 30, w: int = 40,
                    z_mm: float = 600.0) -> np.ndarray:
    """A tilted plane seen by a pinhole camera, (h, w, 3) float32 mm, ~10 % NaN."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = z_mm + 0.3 * u + 0.1 * v + rng.normal(0, 0.05, (h, w))
    xyz = np.stack([(u - w / 2) * z / 500.0, (v - h / 2) * z / 500.0, z], axis=2)
    xyz = xyz.astype(np.float32)
    xyz[rng.random((h, w)) < 0.1] = np.nan
    return xyz


def synthetic_session(seed: int = 0, *, n: int = 3, verification: bool = True,
                      colour: bool = False) -> Session:
    rng = np.random.default_rng(seed)
    s = Session(board=Board(cols=4, rows=11, spacing_mm=15.0, diameter_mm=10.0),
                meta={"robot_id": "gantry-1", "camera_id": "cam-7", "operator": "tester",
                      "tolerance_mm": 0.2, "created": "2026-12-13T10:00:00", "note": [1, 2]})
    s.touches = [s.make_touch(rng.normal(0, 100, 3), corner=c) for c in "ABC"]
    s.touches.append(s.make_touch(rng.normal(0, 100, 3), circle=(5, 1)))

    def station(name: str) -> Station:
        shape = (30, 40, 3) if colour else (30, 40)
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        return Station(name=name, tcp=rng.normal(0, 200, 3), cloud=synthetic_cloud(rng),
                       image=img)

    s.stations = [station(f"P{i}") for i in range(n)]
    if verification:
        s.verification_touches = [s.make_touch(rng.normal(0, 100, 3), corner="D")]
        s.verification_stations = [station("V 0/x")]
    return s


@pytest.fixture
def session() -> Session:
    return synthetic_session(0)
