"""The one station analyzer of the service: detect + lift in the time-limited worker, cached.

A :class:`~calib_core.pipeline.StationAnalysis` is deterministic in its inputs (name, TCP,
image and cloud blobs, board, lift, board fit), so solve, verify, the report and the plan
reuse it instead of detecting and lifting a stored station again.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from typing import Any

from calib_core.board import Board
from calib_core.messages import sentence
from calib_core.options import SolveOptions
from calib_core.pipeline import StationAnalysis
from calib_core.session import Station
from calib_core.values import Cloud, Point3

from . import analysis as analysis_worker
from .config import Settings
from .errors import NotFound, Unprocessable
from .records import SessionRecords, no_session
from .session_view import board_of, fresh
from .store import SessionRec, StationRec

ANALYSIS_CACHE_SIZE = 64


class Analyzer:
    """Station analyses by their inputs (an LRU of ``ANALYSIS_CACHE_SIZE``), else the worker."""

    def __init__(self, settings: Settings, records: SessionRecords) -> None:
        self.settings = settings
        self.records = records
        # StationAnalysis of stored stations (deterministic in their inputs): solve and verify
        # reuse them instead of detecting and lifting every station again
        self._analyses: OrderedDict[tuple, Any] = OrderedDict()
        self._analyses_lock = threading.Lock()

    @staticmethod
    def key(rec: SessionRec, s: StationRec, lift: str, fit_board: bool = False) -> tuple:
        return (s.name, tuple(s.tcp), s.image_blob, s.cloud_blob,
                json.dumps(rec.setup["board"], sort_keys=True), lift, fit_board)

    def remember(self, key: tuple, analysis) -> None:
        with self._analyses_lock:
            self._analyses[key] = analysis
            self._analyses.move_to_end(key)
            while len(self._analyses) > ANALYSIS_CACHE_SIZE:
                self._analyses.popitem(last=False)

    def station_analyses(self, rec: SessionRec, stations: dict,
                         options: SolveOptions) -> list[StationAnalysis]:
        """The one analyzer: the fresh ``stations`` analysed with the options' lift and board
        fit, in order, from the cache or else in the time-limited worker (then cached)."""
        out = []
        board = None
        for s in fresh(stations).values():
            key = self.key(rec, s, options.lift, options.fit_board)
            with self._analyses_lock:
                a = self._analyses.get(key)
            if a is None:
                board = board or board_of(rec)
                # stored after their one validation: restored, not checked again
                station = Station(s.name, Point3.restore(s.tcp),
                                  Cloud.restore(self.records.load_npy(s.cloud_blob)),
                                  self.records.load_npy(s.image_blob) if s.image_blob else None)
                a = self.timed(station, board, options.lift, options.fit_board)
                self.remember(key, a)
            out.append(a)
        return out

    def timed(self, station: Station, board: Board, lift: str,
              fit_board: bool = False) -> StationAnalysis:
        """``analyse_station`` in the worker, stopped after ``analysis_timeout_s`` (coded 422)."""
        name = station.name
        limit = self.settings.analysis_timeout_s
        try:
            return analysis_worker.analyse(station, board, lift=lift, fit_board=fit_board,
                                           timeout_s=limit)
        except analysis_worker.AnalysisTimeout:
            # the detector bounds its own search (calib_core.detect), so this is a safety net:
            # something in detection or lifting took unexpectedly long on this capture
            raise analysis_timeout(name, limit) from None

    def station_analysis(self, session_id: str, name: str, *,
                         lift: str = "plane") -> tuple[StationAnalysis, Board, tuple[int, int]]:
        """A fresh calibration station's analysis (the analyzer: cache or time-limited worker),
        its board and image size (w, h) px; None for the analysis if there is no such station.
        """
        rec = self.records.store.load_session(session_id)
        if rec is None:
            raise NotFound(code="session_not_found",
                           **no_session(session_id))
        board = board_of(rec)
        s = fresh(rec.stations).get(name)
        if s is None:
            return None, board, (0, 0)
        a = self.station_analyses(rec, {name: s}, SolveOptions(lift=lift))[0]
        return a, board, (s.width, s.height)


def analysis_timeout(station: str, limit_s: float) -> Unprocessable:
    """422 ``analysis_timeout``: ``station``'s detect + lift ran past ``limit_s`` s."""
    return Unprocessable(
        code="analysis_timeout", message_code="err_analysis_timeout",
        params={"station": station, "s": f"{limit_s:g}"},
        hint_items=[sentence("hint_analysis_timeout")], station=station, timeout_s=limit_s)
