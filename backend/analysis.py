"""Station analysis with a time limit: ``analyse_station`` runs in a worker process.

A safety net: the detector used to spin for minutes when the board was out of view (OpenCV's
``findCirclesGrid`` searching thousands of noise specks); it now counts blobs first and skips
searches that cannot succeed or would not end (calib_core.detect), answering in < 0.1 s. Should
anything in detection or lifting still run away, in the request's own thread it would hold a
worker thread and a core at 100 % with the operator waiting; here the worker process is killed
after ``timeout_s`` and the capture is refused with ``analysis_timeout``. It costs ~10–25 ms a
capture (the 5 MB cloud crosses a pipe) and one idle process. One worker, shared by every app in the
process, started once (``spawn``: no fork of a threaded server) and restarted after a kill.
Arrays travel over a local pipe between our own processes (never untrusted pickles).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import threading

from calib_core import errors as core_errors
from calib_core.board import Board
from calib_core.pipeline import StationAnalysis, analyse_station
from calib_core.session import Station

log = logging.getLogger("gantrycal.backend.analysis")


class AnalysisTimeout(Exception):
    def __init__(self, timeout_s: float) -> None:
        super().__init__(f"station analysis took longer than {timeout_s:g} s")
        self.timeout_s = timeout_s


def _serve(conn) -> None:  # runs in the worker process
    while True:
        try:
            name, tcp, cloud, image, board_d, lift, fit_board = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):
            return
        try:
            a = analyse_station(Station(name, tcp, cloud, image), Board.from_dict(board_d),
                                lift=lift, fit_board=fit_board)
            conn.send(("ok", a))
        except core_errors.CalibError as e:
            conn.send(("calib", type(e).__name__, e.message, e.hint, e.fields))
        except Exception as e:  # reported to the parent, which logs it as a 500
            conn.send(("exc", repr(e)))


class AnalysisWorker:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._proc = None
        self._conn = None
        self._cold = True  # the next call also waits for the worker's imports (~1 s)

    def _start(self) -> None:
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_serve, args=(child,), daemon=True,
                           name="gantrycal-analysis")
        proc.start()
        child.close()
        self._proc, self._conn = proc, parent
        self._cold = True

    def _kill(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join(5)
        if self._conn is not None:
            self._conn.close()
        self._proc = self._conn = None

    def warm(self) -> None:
        with self._lock:
            if self._proc is None or not self._proc.is_alive():
                self._start()

    def analyse(self, station: Station, board: Board, *, lift: str, fit_board: bool = False,
                timeout_s: float) -> StationAnalysis:
        with self._lock:
            if self._proc is None or not self._proc.is_alive():
                self._kill()
                self._start()
            try:
                self._conn.send((station.name, station.tcp, station.cloud, station.image,
                                 board.to_dict(), lift, fit_board))
                ready = self._conn.poll(timeout_s + (10.0 if self._cold else 0.0))
            except (BrokenPipeError, OSError):
                self._kill()
                raise
            if not ready:
                log.warning("station %s: analysis over %.1f s, worker killed", station.name,
                            timeout_s)
                self._kill()
                raise AnalysisTimeout(timeout_s)
            self._cold = False
            msg = self._conn.recv()
        if msg[0] == "ok":
            return msg[1]
        if msg[0] == "calib":
            cls = getattr(core_errors, msg[1], core_errors.CalibError)
            raise cls(msg[2], hint=msg[3], **msg[4])
        raise RuntimeError(f"station analysis failed in the worker: {msg[1]}")


_WORKER = AnalysisWorker()


def analyse(station: Station, board: Board, *, lift: str, fit_board: bool = False,
            timeout_s: float | None) -> StationAnalysis:
    """``analyse_station`` with a time limit (None: in this thread, no limit)."""
    if timeout_s is None:
        return analyse_station(station, board, lift=lift, fit_board=fit_board)
    return _WORKER.analyse(station, board, lift=lift, fit_board=fit_board, timeout_s=timeout_s)


def warm() -> None:
    """Start the worker ahead of the first capture (called at app startup)."""
    threading.Thread(target=_WORKER.warm, daemon=True, name="analysis-warm").start()
