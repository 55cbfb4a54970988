"""Ground-truth observations without rendering: true camera-frame centres plus Gaussian noise."""

from __future__ import annotations

import numpy as np

from calib_core.board import Board
from calib_core.solve import StationObservation, TouchObservation
from calib_core.transforms import rotation_from_rotvec


def random_rig(rng: np.random.Generator):
    """A random cam2tool (R, T mm) and board centres in base (N, 3) mm, ~400 mm below P0."""
    board = Board()
    R = rotation_from_rotvec(rng.normal(size=3))
    T = rng.normal(size=3) * 50
    tilt = rotation_from_rotvec(rng.normal(size=3) * 0.02)
    b = board.points_mm() @ tilt.T + np.array([300.0, 200.0, -400.0])
    return board, R, T, b


def observe(
    rng, board, R, T, b, tcps, *, cam_sigma=0.0, rob_sigma=0.0, touch_sigma=0.0, gross=None,
    corners="ABCD",
):
    """Stations (camera-frame centres c = Rᵀ(b − t_actual − T)) and touches of the corners."""
    stations = []
    for i, t in enumerate(tcps):
        t_actual = np.asarray(t, float) + rng.normal(size=3) * rob_sigma
        c = (b - t_actual - T) @ R + rng.normal(size=b.shape) * cam_sigma
        stations.append(StationObservation(f"S{i}", t, c))
    touches = []
    for name in corners:
        k = board.corner_index(name)
        base = b[k] + rng.normal(size=3) * touch_sigma
        if gross and name in gross:
            base = base + np.asarray(gross[name], float)
        touches.append(TouchObservation(k, base, name))
    return stations, touches


P0 = np.array([300.0, 200.0, 0.0])
PAPER_TCPS = [P0, P0 + [40, 0, 0], P0 + [0, 40, 0]]
