"""Calibration: solve, verify and accept a session, and its stored solve outcome.

The outcome is stored once (``rec.result`` with its :class:`~calib_core.options.SolveOptions`,
``rec.verification``) and read by exports, the report and verify; never solved again.
Accepting hands the result (with what its exports need) to the registry.
"""

from __future__ import annotations

import time

from calib_core.consistency import InconsistentDataError
from calib_core.errors import InvalidInputError
from calib_core.jsonable import jsonable
from calib_core.messages import sentence
from calib_core.options import SolveOptions
from calib_core.outcome import StoredCalibration, result_from_dict, stored_outcome
from calib_core.pipeline import calibrate, verify_analyses
from calib_core.verify import check_tolerance_mm

from . import fixes
from . import workflow as wf
from .analyzer import Analyzer
from .config import Settings
from .errors import Conflict, NotFound, Unprocessable
from .records import SessionRecords, no_session
from .registry import Registry, utc
from .session_data import mark_stale
from .session_view import board_of, fresh
from .store import SessionRec


def solve_options_of(rec: SessionRec) -> SolveOptions:
    """The options the stored result was solved with (``result.options.solve_options``;
    records from before SolveOptions: their method and lift — the corrections they applied
    are in the result itself)."""
    info = rec.result_info or {}
    stored = ((rec.result or {}).get("options") or {}).get("solve_options")
    return SolveOptions.from_dict(stored or {"method": info.get("method"),
                                             "lift": info.get("lift")},
                                  method=rec.setup["method"], lift=rec.setup["lift"])


def hand_over(rec: SessionRec) -> dict:
    """What an accepted calibration keeps beside its result to export it again unchanged:
    the solve options and time, the verification, board and people."""
    return {"solve_options": solve_options_of(rec).to_dict(),
            "solved_at": rec.result_info.get("solved_at"),
            "verification": rec.verification if not rec.verification_stale else None,
            "board": rec.setup["board"],
            "meta": {k: rec.setup.get(k) for k in ("robot_id", "camera_id", "operator",
                                                    "tolerance_mm")}}


class Calibration:
    """Solve, verify, accept (no HTTP) and the session's stored outcome."""

    def __init__(self, settings: Settings, records: SessionRecords, analyzer: Analyzer,
                 consistency: fixes.ConsistencyCache, registry: Registry) -> None:
        self.settings = settings
        self.records = records
        self.store = records.store
        self.events = records.events
        self.analyzer = analyzer
        self.consistency = consistency
        self.registry = registry

    def solve(self, session_id: str, body: dict, if_match: int | None) -> dict:
        with self.records.session(session_id, if_match) as rec:
            expected = rec.revision
            new_state = self.records.advance(rec, wf.Event.SOLVE)
            options = SolveOptions.from_dict(body, method=rec.setup["method"],
                                             lift=rec.setup["lift"])
            method, lift = options.method, options.lift
            session = self.records.core_session(rec, verification=False, captures=False)
            analyses = self.analyzer.station_analyses(rec, rec.stations, options)
            try:
                outcome = calibrate(session, options=options,
                                    tolerance_mm=rec.setup["tolerance_mm"], analyses=analyses)
            except InconsistentDataError as e:  # 422 naming the mistake, with the fix's route
                e.fields["fix"] = fixes.offered_fix(
                    rec, self.consistency.report(rec, board_of(rec)))
                raise
            result = outcome.result.to_dict()
            result["touch_checks"] = outcome.touch_checks
            result["stations"] = [
                {k: v for k, v in a.to_dict().items() if k not in ("centres_cam", "detection")}
                for a in outcome.stations]
            result["timings_ms"] = outcome.timings_ms
            rec.result = jsonable(result)
            rec.result_info = {"method": method, "lift": lift, "solved_at": time.time(),
                               "stations": [a.name for a in outcome.stations]}
            rec.result_stale = False
            became = mark_stale(rec, wf.Event.SOLVE, f"re-solved with {method}/{lift}",
                                      sentence("stale_resolved", method=method, lift=lift))
            rec.stale = [x for x in rec.stale if x["what"] != "result"]
            # verification data taken after an earlier solve stays valid (same board poses)
            if new_state is wf.State.SOLVED and not fresh(rec.verification_touches) \
                    and not fresh(rec.verification_stations):
                rec.verification_started = False
            rec.state = new_state.value
            view, _ = self.records.save(rec, expected, "solved", method=method, lift=lift)
            return {**view, "warnings": rec.result.get("warnings", []),
                    "became_stale": became}

    def verify(self, session_id: str, body: dict, if_match: int | None) -> dict:
        with self.records.session(session_id, if_match) as rec:
            expected = rec.revision
            state = wf.State(rec.state)
            # validate the state with either outcome before the (slower) computation
            self.records.advance(rec, wf.Event.VERIFY_PASS)
            tol = body.get("tolerance_mm")
            tol = check_tolerance_mm(rec.setup["tolerance_mm"] if tol is None else tol)
            session = self.records.core_session(rec, verification=True, captures=False)
            analyses = self.analyzer.station_analyses(rec, rec.verification_stations,
                                              solve_options_of(rec))
            usable = [a for a in analyses if a.usable]
            result = None
            if usable:
                # the stored result's camera_to_commanded (cam2tool without corrections) on
                # the raw points, as /transform applies it (calib_core.pipeline)
                result = verify_analyses(result_from_dict(rec.result), session.board,
                                         session.verification_touches, analyses,
                                         tolerance_mm=tol)
            if result is None:
                raise Unprocessable(code="degenerate_data",
                                    message_code="err_no_usable_verification",
                                    hint_items=[sentence("hint_capture_verification")])
            event = wf.Event.VERIFY_PASS if result.passed else wf.Event.VERIFY_FAIL
            new_state = wf.advance(state, event)
            rec.verification = jsonable(result.to_dict())
            rec.verification["stations"] = [a.name for a in usable]
            rec.verification["verified_at"] = time.time()
            rec.verification_stale = False
            rec.stale = [x for x in rec.stale if x["what"] != "verification_result"]
            if body.get("tolerance_mm") is not None:
                rec.setup["tolerance_mm"] = tol
            rec.state = new_state.value
            view, _ = self.records.save(rec, expected, "verified", passed=result.passed)
            return view

    def accept(self, session_id: str, body: dict, if_match: int | None) -> dict:
        with self.records.session(session_id, if_match) as rec:
            expected = rec.revision
            new_state = self.records.advance(rec, wf.Event.ACCEPT)
            name = body.get("name")
            if name is not None and self.store.find_calibration_by_name(name) is not None:
                raise Conflict(code="name_taken", name=name,
                               message_code="err_name_taken", params={"name": repr(name)},
                               hint_items=[sentence("hint_choose_name")])
            if self.settings.require_operator and not (
                    (body.get("accepted_by") or rec.setup.get("operator") or "").strip()):
                raise InvalidInputError(
                    field="accepted_by", message_code="err_accepted_by_required",
                    hint_items=[sentence("hint_accepted_by_type")])
            v = rec.verification or {}
            cal = {
                "session_id": rec.id,
                "robot_id": rec.setup["robot_id"], "camera_id": rec.setup["camera_id"],
                "name": name, "accepted_by": body.get("accepted_by") or rec.setup["operator"],
                "method": rec.result_info["method"], "lift": rec.result_info["lift"],
                "cam2tool": rec.result["cam2tool"],
                "result": {**rec.result, "hand_over": hand_over(rec)},
                "verification": {k: v.get(k) for k in ("mean_mm", "rms_mm", "max_mm",
                                                       "tolerance_mm", "passed")}
                | {"points": len(v.get("points", []))},
            }
            rec.state = new_state.value
            view, cal_id = self.records.save(rec, expected, "accepted", calibration=cal)
        self.registry.invalidate()
        self.events.publish("calibration", rec.id, what="accepted", calibration_id=cal_id)
        return {**view, "calibration": self.registry.calibration(cal_id)}

    # ------------------------------------------------------------------ stored outcome
    def stored_calibration(self, session_id: str, *, report: bool = False) -> StoredCalibration:
        """The session's stored solve outcome (never solved again), for exports and reports.

        ``report``: also the captures and the station analyses (from the analyzer's cache) for
        the report's thumbnails and warnings.
        """
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(code="session_not_found",
                           **no_session(session_id))
        if rec.result is None or rec.result_stale:
            stale = rec.result is not None
            raise Conflict(
                f"session {session_id}: its data changed after the solve, the solve result is "
                "stale" if stale else f"session {session_id} has no solve result yet",
                code="result_stale" if stale else "not_solved",
                session_id=session_id,
                message_code="err_result_stale" if stale else "err_not_solved",
                params={"session_id": str(session_id)},
                hint_items=[sentence("hint_solve_then_export")])
        session = self.records.core_session(rec, verification=True, captures=report)
        verification = rec.verification if not rec.verification_stale else None
        stations = v_stations = None
        if report:
            options = solve_options_of(rec)
            stations = self.analyzer.station_analyses(rec, rec.stations, options)
            v_stations = self.analyzer.station_analyses(rec, rec.verification_stations, options)
        outcome = stored_outcome(rec.result, verification, stations=stations,
                                 verification_stations=v_stations)
        accepted_at = None  # an accepted session's report is dated by its acceptance
        if rec.state == wf.State.ACCEPTED.value and rec.calibration_id is not None:
            cal = self.store.get_calibration(rec.calibration_id)
            accepted_at = utc(cal.accepted_at) if cal is not None else None
        return StoredCalibration(outcome, session, utc(rec.result_info.get("solved_at")),
                                 accepted_at)
