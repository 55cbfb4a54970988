"""Camera-side displacement of each station from the first, with the commanded move.

For every station s after the first (P0) that shares at least ``min_common`` circles with P0:
``d_s`` = mean over those common circles of ``c_s − c_0`` (camera frame, mm) and ``m_s`` =
``tcp_s − tcp_0`` (base frame, mm). One pass over all stations at once (no per-station Python
work beyond stacking), so its cost grows linearly with the number of stations; the protocol
checks, the systematic-error estimate and the solve diagnostics share it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .solve import StationObservation


@dataclass
class Moves:
    """Displacements of the stations that share ≥ ``min_common`` circles with the first.

    ``index``: positions in the station list (k,); ``seen_mm``: ``d_s`` (k, 3) camera mm;
    ``commanded_mm``: ``m_s`` (k, 3) base mm; ``common``: circles shared with P0 (k,).
    """

    index: np.ndarray
    seen_mm: np.ndarray
    commanded_mm: np.ndarray
    common: np.ndarray


def moves_from_first(stations: list[StationObservation], min_common: int = 3) -> Moves:
    """:class:`Moves` of ``stations[1:]`` against ``stations[0]`` (module docstring)."""
    if len(stations) < 2:
        return Moves(np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, int))
    p0 = stations[0]
    C = np.stack([s.centres_cam for s in stations[1:]])  # (n−1, N, 3)
    common = np.all(np.isfinite(C), axis=2) & p0.visible[None]  # (n−1, N)
    count = common.sum(axis=1)
    keep = np.flatnonzero(count >= min_common)
    diff = np.where(common[keep, :, None], C[keep] - p0.centres_cam[None], 0.0)
    # summed circle by circle in order, then divided: the same numbers as np.mean over the
    # common circles of each station (a skipped circle adds an exact zero)
    seen = diff.sum(axis=1) / count[keep, None]
    tcps = np.array([s.tcp for s in stations[1:]], dtype=float).reshape(-1, 3)
    return Moves(keep + 1, seen, tcps[keep] - p0.tcp, count[keep])
