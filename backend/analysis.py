"""Station analysis with a time limit: ``analyse_station`` runs in a worker process
(backend/workers.py).

A safety net: the detector used to spin for minutes when the board was out of view (OpenCV's
``findCirclesGrid`` searching thousands of noise specks); it now counts blobs first and skips
searches that cannot succeed or would not end (calib_core.detect), answering in < 0.1 s. Should
anything in detection or lifting still run away, in the request's own thread it would hold a
worker thread and a core at 100 % with the operator waiting; here the worker process is killed
after ``timeout_s`` and the capture is refused with ``analysis_timeout``. It costs ~10–25 ms a
capture (the 5 MB cloud crosses a pipe).
"""

from __future__ import annotations

import logging
import threading

from calib_core.board import Board
from calib_core.pipeline import StationAnalysis, analyse_station
from calib_core.session import Station

from . import workers

log = logging.getLogger("gantrycal.backend.analysis")


class AnalysisTimeout(Exception):
    def __init__(self, timeout_s: float) -> None:
        super().__init__(f"station analysis took longer than {timeout_s:g} s")
        self.timeout_s = timeout_s


def _analyse_job(name, tcp, cloud, image, board_d, lift, fit_board) -> StationAnalysis:
    # runs in a worker process (backend/workers.py)
    return analyse_station(Station(name, tcp, cloud, image), Board.from_dict(board_d),
                           lift=lift, fit_board=fit_board)


def analyse(station: Station, board: Board, *, lift: str, fit_board: bool = False,
            timeout_s: float | None) -> StationAnalysis:
    """``analyse_station`` with a time limit (None: in this thread, no limit)."""
    if timeout_s is None:
        return analyse_station(station, board, lift=lift, fit_board=fit_board)
    try:
        args = (station.name, station.tcp, station.cloud, station.image, board.to_dict(), lift,
                fit_board)
        return workers.ANALYSIS_POOL.run(_analyse_job, args, timeout_s=timeout_s)
    except workers.PoolBusy as e:
        from .upload_parsing import busy

        raise busy(e) from None
    except workers.JobTimeout:
        log.warning("station %s: analysis over %.1f s, worker killed", station.name, timeout_s)
        raise AnalysisTimeout(timeout_s) from None


def warm() -> None:
    """Start a worker ahead of the first capture (called at app startup)."""
    threading.Thread(target=workers.ANALYSIS_POOL.warm, daemon=True,
                     name="analysis-warm").start()
