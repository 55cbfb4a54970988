"""The calibration service: sessions driven through the workflow, checks, persistence, events.

Routers call these methods and return what they give; refusals are raised and mapped to HTTP
in :mod:`backend.errors` (caught here only to turn an internal condition into a coded refusal:
a revision conflict, an analysis timeout, a bundle import that must leave nothing behind).
Every write is: lock the session → check the revision → check the data → compute → one store
transaction → publish an event.
"""

from __future__ import annotations

import io
import json
import logging
import math
import threading
import time
import uuid
import zipfile
from collections import OrderedDict, defaultdict
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any

import numpy as np

from calib_core.board import Board
from calib_core.consistency import InconsistentDataError
from calib_core.errors import InvalidInputError
from calib_core.formats import bundle_to_zip_bytes, read_bundle
from calib_core.formats.images import encode_png
from calib_core.jsonable import jsonable
from calib_core.messages import sentence
from calib_core.options import LIFTS, METHODS, SolveOptions, check_choice
from calib_core.outcome import StoredCalibration, result_from_dict, stored_outcome
from calib_core.pipeline import (
    NOISE_SETTINGS,
    StationAnalysis,
    calibrate,
    check_touches,
    verify_analyses,
)
from calib_core.session import Session, Station, check_point3

from . import analysis as analysis_worker
from . import fixes, verdicts
from . import workflow as wf
from .config import Settings
from .errors import Conflict, NotFound, PayloadTooLarge, StaleRevision, Unprocessable
from .events import EventBroker
from .sim_rig import SimulatedRig
from .sources import CameraSource, RobotTcp
from .store import (
    NameTaken,
    RevisionConflict,
    SessionRec,
    StationRec,
    Store,
    StoreUnavailable,
    TouchRec,
)

log = logging.getLogger("gantrycal.backend.service")

ANALYSIS_CACHE_SIZE = 64


def npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def parse_if_match(value: str | None) -> int | None:
    """``If-Match: 5``, ``"5"`` or ``W/"5"`` → 5; ``*`` or absent → None."""
    if value is None:
        return None
    v = value.strip()
    if v in ("", "*"):
        return None
    if v.startswith("W/"):
        v = v[2:]
    v = v.strip('"')
    try:
        return int(v)
    except ValueError:
        raise Unprocessable(
            f"If-Match must be a session revision number, got {value!r}",
            code="invalid_if_match", hint='send the "revision" of the session you read, e.g. 7',
            message_code="err_if_match", params={"value": repr(value)},
            hint_items=[sentence("hint_if_match",
                                 'send the "revision" of the session you read, e.g. 7')],
        ) from None


class Service:
    def __init__(self, settings: Settings, store: Store, events: EventBroker,
                 camera: CameraSource, robot: RobotTcp, sim: SimulatedRig | None) -> None:
        self.settings = settings
        self.store = store
        self.events = events
        self.camera = camera
        self.robot = robot
        self.sim = sim
        self._locks: dict[str, threading.Lock] = defaultdict(threading.Lock)
        self._locks_guard = threading.Lock()
        self._cal_cache: dict[tuple, Any] = {}
        self._cal_lock = threading.Lock()
        # bumped by every invalidation: a lookup that started before one does not fill the cache
        self._cal_gen = 0
        # another server on the same database accepted/activated: drop the cached answers
        store.watch_calibrations(self._invalidate_calibrations)
        # StationAnalysis of stored stations (deterministic in their inputs): solve and verify
        # reuse them instead of detecting and lifting every station again
        self._analyses: OrderedDict[tuple, Any] = OrderedDict()
        self._analyses_lock = threading.Lock()
        self._consistency = fixes.ConsistencyCache()  # gross-mistake analysis per session data
        from .plc_plan import PlcPlanner

        self.plc = PlcPlanner(self, tolerance_mm=settings.plc_tolerance_mm,
                              settle_s=settings.plc_settle_s)
        from .failed_captures import FailedCaptures

        self.failed_captures = FailedCaptures()

    def next_move(self, session_id: str, arm: bool = True) -> dict:
        """The next station of the session's plan for the gantry (backend/plc_plan.py)."""
        return self.plc.next_move(session_id, arm=arm)

    @staticmethod
    def _analysis_key(rec: SessionRec, s: StationRec, lift: str, fit_board: bool = False) -> tuple:
        return (s.name, tuple(s.tcp), s.image_blob, s.cloud_blob,
                json.dumps(rec.setup["board"], sort_keys=True), lift, fit_board)

    def _remember(self, key: tuple, analysis) -> None:
        with self._analyses_lock:
            self._analyses[key] = analysis
            self._analyses.move_to_end(key)
            while len(self._analyses) > ANALYSIS_CACHE_SIZE:
                self._analyses.popitem(last=False)

    def _station_analyses(self, rec: SessionRec, stations: dict,
                          options: SolveOptions) -> list[StationAnalysis]:
        """The one analyzer: the fresh ``stations`` analysed with the options' lift and board
        fit, in order, from the cache or else in the time-limited worker (then cached)."""
        out = []
        board = None
        for s in self._fresh(stations).values():
            key = self._analysis_key(rec, s, options.lift, options.fit_board)
            with self._analyses_lock:
                a = self._analyses.get(key)
            if a is None:
                board = board or self._board(rec)
                station = Station(s.name, s.tcp, self._load_npy(s.cloud_blob),
                                  self._load_npy(s.image_blob) if s.image_blob else None)
                a = self._timed_analysis(station, board, options.lift, options.fit_board)
                self._remember(key, a)
            out.append(a)
        return out

    # ------------------------------------------------------------------ helpers
    @contextmanager
    def _session(self, session_id: str, if_match: int | None):
        """Lock, load and revision-check a session; yields the record."""
        with self._locks_guard:
            lock = self._locks.get(session_id)
        if lock is None and self.store.load_session(session_id) is not None:
            with self._locks_guard:  # locks only for sessions that exist
                lock = self._locks.setdefault(session_id, threading.Lock())
        with lock or threading.Lock():
            rec = self.store.load_session(session_id)
            if rec is None:
                raise NotFound(
                    f"no session {session_id!r}", code="session_not_found",
                    hint="list the sessions with GET /api/v1/sessions", session_id=session_id,
                    **_no_session(session_id),
                )
            if if_match is not None and if_match != rec.revision:
                raise StaleRevision(
                    f"session {session_id} is at revision {rec.revision}, not {if_match}: "
                    "someone else changed it",
                    hint="reload the session (GET) and redo your change on the new revision",
                    session_id=session_id, revision=rec.revision, if_match=if_match,
                    message_code="err_stale_revision",
                    params={"session_id": str(session_id), "revision": str(rec.revision),
                            "if_match": str(if_match)},
                    hint_items=[sentence("hint_reload_redo", "reload the session (GET) and redo "
                                         "your change on the new revision")],
                )
            yield rec

    def _save(self, rec: SessionRec, expected: int, what: str, calibration=None, **extra):
        try:
            rec, cal_id = self.store.save_session(rec, expected, calibration)
        except RevisionConflict as e:  # a writer outside this process (or a bug)
            raise StaleRevision(str(e), hint="reload the session and retry",
                                revision=e.actual, message_code="err_revision_conflict",
                                params={"session_id": str(e.session_id),
                                        "actual": str(e.actual), "expected": str(e.expected)},
                                hint_items=[sentence("hint_reload_retry",
                                                     "reload the session and retry")]) from None
        except NameTaken as e:  # another server took the name between our check and write
            raise Conflict(str(e), code="name_taken", hint="choose another name", name=e.name,
                           message_code="err_name_taken", params={"name": repr(e.name)},
                           hint_items=[sentence("hint_choose_name", "choose another name")]
                           ) from None
        view = self.view(rec)
        self.events.publish(
            "session", rec.id, what=what, state=rec.state, revision=rec.revision,
            next_action=view["next_action"], **extra,
        )
        return view, cal_id

    def _advance(self, rec: SessionRec, event: wf.Event) -> wf.State:
        try:
            new = wf.advance(wf.State(rec.state), event)
        except wf.InvalidTransition as e:
            e.session_fields = {
                "session_id": rec.id, "revision": rec.revision,
                "next_action": self._next_action(rec).to_dict(),
            }
            raise
        return new

    @staticmethod
    def _board(rec: SessionRec) -> Board:
        return Board.from_dict(rec.setup["board"])

    @staticmethod
    def _fresh(items: dict) -> dict:
        return {k: v for k, v in items.items() if not v.stale}

    def _facts(self, rec: SessionRec) -> wf.Facts:
        v = rec.verification if not rec.verification_stale else None
        return wf.Facts(
            corners=frozenset(self._fresh(rec.touches)),
            stations=tuple(self._fresh(rec.stations)),
            verification_corners=frozenset(self._fresh(rec.verification_touches)),
            verification_stations=len(self._fresh(rec.verification_stations)),
            verification_mean_mm=(v or {}).get("mean_mm"),
            verification_max_mm=(v or {}).get("max_mm"),
            tolerance_mm=float(rec.setup.get("tolerance_mm", 0.2)),
            verification_started=rec.verification_started,
        )

    def _next_action(self, rec: SessionRec) -> wf.NextAction:
        return wf.next_action(wf.State(rec.state), self._facts(rec))

    def _mark_stale(self, rec: SessionRec, event: wf.Event, reason: str,
                    reason_item: dict | None = None) -> list[str]:
        """Mark what ``event`` invalidates; returns the names of what became stale.

        ``reason_item``: the reason as a sentence (code + params) for translated UIs."""
        became = []
        for what in wf.INVALIDATES.get(event, ()):
            if what == "result" and rec.result is not None and not rec.result_stale:
                rec.result_stale = True
                became.append(what)
            elif (what == "verification_result" and rec.verification is not None
                  and not rec.verification_stale):
                rec.verification_stale = True
                became.append(what)
            elif what == "verification_data" and rec.verification_started:
                items = [*rec.verification_touches.values(),
                         *rec.verification_stations.values()]
                if any(not i.stale for i in items):
                    for i in items:
                        i.stale = True
                    became.append(what)
                rec.verification_started = False
        for what in became:
            rec.stale = [s for s in rec.stale if s["what"] != what]
            rec.stale.append({"what": what, "reason": reason, "at": time.time(),
                              "reason_item": reason_item or sentence("text", reason)})
        return became

    # ------------------------------------------------------------------ views
    def view(self, rec: SessionRec) -> dict[str, Any]:
        def touches(d):
            return {k: {"corner": t.corner, "base": t.base, "source": t.source,
                        "recorded_at": t.recorded_at, "stale": t.stale, "warnings": t.warnings,
                        "warning_items": _touch_items(t)}
                    for k, t in sorted(d.items())}

        def stations(d, phase):
            return [self._station_view(rec, s, phase) for s in d.values()]

        stale_list = [s for s in rec.stale if (
            (s["what"] == "result" and rec.result_stale)
            or (s["what"] == "verification_result" and rec.verification_stale)
            or (s["what"] == "verification_data" and any(
                i.stale for i in [*rec.verification_touches.values(),
                                  *rec.verification_stations.values()])))]
        return jsonable({
            "id": rec.id,
            "state": rec.state,
            "revision": rec.revision,
            "next_action": self._next_action(rec).to_dict(),
            "created_at": rec.created_at,
            "updated_at": rec.updated_at,
            "setup": {k: v for k, v in rec.setup.items() if not k.startswith("_")},
            "touches": touches(rec.touches),
            "touch_checks": rec.setup.get("_touch_checks", {}).get("calibration", []),
            "stations": stations(rec.stations, "calibration"),
            "result": rec.result,
            "result_info": rec.result_info,
            "result_stale": rec.result_stale,
            "solve_verdict": verdicts.solve_verdict(rec),
            "touch_tolerance_mm": verdicts.touch_tolerance_mm(),
            "verification": {
                "started": rec.verification_started,
                "touches": touches(rec.verification_touches),
                "touch_checks": rec.setup.get("_touch_checks", {}).get("verification", []),
                "stations": stations(rec.verification_stations, "verification"),
                "result": rec.verification,
                "result_stale": rec.verification_stale,
            },
            "stale": stale_list,
            "calibration_id": rec.calibration_id,
            **self._consistency_view(rec),
        })

    def _consistency_view(self, rec: SessionRec) -> dict[str, Any]:
        """``consistency`` (gross-mistake analysis, from P0 + three corners on), the fixes
        applied so far and, while the data disagree, ``next_action`` = fix the mistake."""
        out: dict[str, Any] = {"consistency": None, "fixes_applied": rec.setup.get("_fixes", [])}
        if rec.state == wf.State.ACCEPTED.value:
            return out
        c = fixes.view(rec, self._consistency.report(rec, self._board(rec)))
        out["consistency"] = c
        if c and not c["consistent"]:
            out["next_action"] = {"code": "fix_mistake", "message": c["message"],
                                  "message_code": "fix_mistake", "fix": c["fix"], "params": {
                                      "mistake": sentence(c["message_code"], c["message"],
                                                          **c["params"])}}
        return out

    def apply_fix(self, session_id: str, code: str, if_match: int | None) -> dict:
        """Apply the fix the consistency analysis offers now for mistake ``code``."""
        with self._session(session_id, if_match) as rec:
            expected = rec.revision
            self._precheck(rec, "calibration")
            offered = fixes.offered_fix(rec, self._consistency.report(rec, self._board(rec)))
            if offered is None or offered["code"] != code:
                raise Conflict(
                    f"no fix for {code!r} is offered for this session's data now",
                    code="fix_not_offered", hint="reload the session: its consistency shows "
                    "what is offered", message_code="err_fix_not_offered",
                    params={"code": code}, hint_items=[sentence(
                        "hint_reload_consistency", "reload the session: its consistency shows "
                        "what is offered")],
                    offered=None if offered is None else offered["code"])
            fixes.apply(rec, offered, self.store)
            became = self._mark_stale(rec, wf.Event.STATIONS_DONE, f"fix {code} applied",
                                      sentence("stale_fix_applied", f"fix {code} applied",
                                               mistake=code))
            view, _ = self._save(rec, expected, "fix_applied", code=code)
            return {**view, "fix_applied": rec.setup["_fixes"][-1], "became_stale": became}

    def _station_view(self, rec: SessionRec, s: StationRec, phase: str) -> dict:
        base = f"/api/v1/sessions/{rec.id}/{'' if phase == 'calibration' else 'verification/'}"
        return {
            "name": s.name, "tcp": s.tcp, "tcp_source": s.tcp_source, "stale": s.stale,
            "recorded_at": s.recorded_at, "width": s.width, "height": s.height,
            "circles_found": s.summary.get("circles_found"),
            "circles_expected": s.summary.get("circles_expected"),
            "valid_fraction": s.summary.get("valid_fraction"),
            "warnings": s.summary.get("warnings", []),
            "warning_items": s.summary.get("warning_items")
            or [sentence("text", w) for w in s.summary.get("warnings", [])],
            "detection": s.summary.get("detection"),
            # circles found in the image without a valid 3D point (holes in the cloud)
            "holes": [i for i, p in enumerate(s.summary.get("centres_cam") or [])
                      if p is None or None in p],
            "image_url": f"{base}stations/{s.name}/image.png",
        }

    # ------------------------------------------------------------------ sessions
    def create_session(self, body: dict) -> dict:
        board_d = body.get("board")
        if board_d is None:
            board = self.sim.board if self.sim is not None else Board()
        else:
            board = Board.from_dict(board_d)
        method = body.get("method") or "lsq"
        lift = body.get("lift") or "plane"
        _check_choice("method", method, METHODS)
        _check_choice("lift", lift, LIFTS)
        if self.settings.require_operator and not (body.get("operator") or "").strip():
            raise InvalidInputError(
                "the operator's name is missing: this server records who made each calibration",
                field="operator", message_code="err_operator_required",
                hint="type the operator's name in the set-up")
        plan = body.get("plan") or "recommended"
        _check_choice("plan", plan, ("recommended", "paper"))
        tol = float(body.get("tolerance_mm") or 0.2)
        if not (0 < tol <= 100):
            raise InvalidInputError("the tolerance must be more than 0 and at most 100 mm, "
                                    f"got {tol}",
                                    field="tolerance_mm", message_code="err_tolerance_range",
                                    params={"tol": str(tol)})
        now = time.time()
        rec = SessionRec(
            id=uuid.uuid4().hex[:12], created_at=now, updated_at=now, revision=1,
            state=wf.INITIAL_STATE.value,
            setup={
                "board": board.to_dict(), "tolerance_mm": tol, "method": method, "lift": lift,
                "robot_id": body.get("robot_id") or "default",
                "camera_id": body.get("camera_id") or "default",
                "operator": body.get("operator"), "notes": body.get("notes"),
                "plan": plan,
                # noise settings (solver priors, calib_core.pipeline.NOISE_SETTINGS)
                **{k: float(body[k]) for k in NOISE_SETTINGS if body.get(k) is not None},
            },
        )
        self.store.create_session(rec)
        view = self.view(rec)
        items = []
        if self.sim is not None and board != self.sim.board:
            items.append(sentence(
                "board_differs_from_sim", "this board differs from the simulated rig's board: "
                "sim captures will not find it"))
        self.events.publish("session", rec.id, what="created", state=rec.state,
                            revision=rec.revision, next_action=view["next_action"])
        return {**view, "warnings": [w["message"] for w in items], "warning_items": items}

    def get_session(self, session_id: str) -> dict:
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(f"no session {session_id!r}", code="session_not_found",
                           hint="list the sessions with GET /api/v1/sessions",
                           session_id=session_id, **_no_session(session_id))
        return self.view(rec)

    def list_sessions(self) -> list[dict]:
        return self.store.list_sessions()

    def delete_session(self, session_id: str, if_match: int | None) -> dict:
        with self._session(session_id, if_match) as rec:
            self.store.delete_session(rec.id)
        with self._locks_guard:
            self._locks.pop(session_id, None)
        self.events.publish("session", session_id, what="deleted", state=None, revision=None)
        self._collect_blobs()
        return {"deleted": session_id}

    def _collect_blobs(self) -> None:
        """Remove the capture files no session or calibration names any more (after a delete)."""
        try:
            files, size = self.store.collect_blobs()
        except (OSError, StoreUnavailable):
            # the delete itself went through: the files go at the next collection
            log.exception("collecting unreferenced capture files failed")
            return
        if files:
            log.info("removed %d unreferenced capture files (%.1f MB)", files, size / 1e6)

    # ------------------------------------------------------------------ touches
    def put_touch(self, session_id: str, phase: str, corner: str, body: dict,
                  if_match: int | None) -> dict:
        corner = str(corner).upper()
        if corner not in wf.CORNERS:
            raise InvalidInputError(f"unknown corner {corner!r}", hint="corners are A, B, C, D",
                                    corner=corner, message_code="err_unknown_corner",
                                    params={"corner": repr(corner)}, hint_code="hint_corners")
        with self._session(session_id, if_match) as rec:
            expected = rec.revision
            board = self._board(rec)
            # state check before touching the robot: a refused touch must not move the sim
            self._precheck(rec, phase)
            if body.get("from_robot") and body.get("base") is not None:
                raise InvalidInputError("give either 'base' or 'from_robot', not both",
                                        message_code="err_touch_base_and_robot")
            if phase == "verification" and (body.get("from_robot") or body.get("base")):
                self._start_verification(rec)
            if body.get("from_robot"):
                if self.sim is not None:
                    base, source = self.sim.touch(corner), "sim"
                else:
                    base, source = self.robot.require(rec.setup["robot_id"])
            elif body.get("base") is not None:
                base, source = check_point3(body["base"], name=f"touch {corner}"), "typed"
            else:
                raise InvalidInputError(
                    f"touch {corner}: give 'base' [x, y, z] in mm or 'from_robot': true",
                    field="base", message_code="err_touch_no_base", params={"corner": corner},
                )
            return self._record_touch(rec, expected, board, phase, corner, base, source)

    def _precheck(self, rec: SessionRec, phase: str) -> None:
        """Raise the 409 of the data event this phase would send, before any side effect."""
        if phase == "calibration":
            if rec.state == wf.State.ACCEPTED.value:
                self._advance(rec, wf.Event.TOUCHES_DONE)
        else:
            self._advance(rec, wf.Event.VERIFICATION_DATA_DONE)

    def _start_verification(self, rec: SessionRec) -> None:
        """First verification data after a solve: the board is moved (the sim does it)."""
        if not rec.verification_started and self.sim is not None:
            self.sim.move_board()
            self.events.publish("sim", None, what="board_moved")

    def _record_touch(self, rec, expected, board, phase, corner, base, source) -> dict:
        touches = rec.touches_of(phase)
        touches[corner] = TouchRec(corner, [float(v) for v in base], source, time.time())
        fresh = self._fresh(touches)
        if phase == "calibration":
            event = wf.touch_event(set(fresh))
        else:
            event = wf.verification_event(set(fresh),
                                          len(self._fresh(rec.verification_stations)))
        new_state = self._advance(rec, event)
        became = self._mark_stale(rec, event, f"touch {corner} was redone",
                                  sentence("stale_touch_redone", "", corner=corner))
        if phase == "verification":
            rec.verification_started = True
        # immediate check: the touches against the board geometry, from two corners on
        core_touches = [Session(board=board).make_touch(t.base, corner=t.corner)
                        for t in self._fresh(touches).values()]
        checks = jsonable(check_touches(board, core_touches))
        rec.setup.setdefault("_touch_checks", {})[phase] = checks
        items = [_item(c) for c in checks if not c.get("ok", True)]
        for k, t in self._fresh(touches).items():  # every touch: a new one can clear another
            t.warning_items = [_item(c) for c in checks if c["corner"] == k
                               and not c.get("ok", True)]
            t.warnings = [w["message"] for w in t.warning_items]
        if phase == "verification" and corner in self._fresh(rec.touches):
            moved = float(np.linalg.norm(np.asarray(base, float)
                                         - np.asarray(rec.touches[corner].base, float)))
            if moved < self.settings.board_moved_min_mm:
                items.append(sentence(
                    "board_not_moved",
                    f"verification touch {corner} is only {moved:.2f} mm from calibration touch "
                    f"{corner}: the board seems not to have moved — move it to a new pose, "
                    "else the verification checks nothing new", corner=corner, mm=f"{moved:.2f}"))
        if phase == "calibration" and any(
                i.stale for i in [*rec.verification_touches.values(),
                                  *rec.verification_stations.values()]) and became:
            items.append(sentence(
                "verification_stale", "calibration data changed after verification began: the "
                "verification data is stale, move the board and verify again"))
        rec.state = new_state.value
        view, _ = self._save(rec, expected, f"{phase}_touch", corner=corner)
        return {**view, "touch": view_touch(touches[corner]),
                "warnings": [w["message"] for w in items], "warning_items": items,
                "became_stale": became}

    # ------------------------------------------------------------------ stations
    def put_station_capture(self, session_id: str, phase: str, name: str, body: dict,
                            if_match: int | None) -> dict:
        _check_station_name(name)
        with self._session(session_id, if_match) as rec:
            expected = rec.revision
            self._precheck_station(rec, phase)
            if self.camera.kind == "upload":
                self.camera.capture()  # raises: there is no camera to trigger
            tcp = body.get("tcp")
            if tcp is not None:
                tcp = check_point3(tcp, name="tcp")
            # the move check is cheap: refuse a too-short move before capturing
            planned = tcp if tcp is not None else (self.sim.tcp if self.sim else None)
            if planned is not None:
                self._check_move(rec, phase, name, planned)
            if phase == "verification":
                self._start_verification(rec)
            cap = self.camera.capture(tcp, file=body.get("file"))
            tcp_used, tcp_source = cap.tcp, cap.tcp_source
            if tcp_used is None:
                tcp_used, tcp_source = self.robot.require(rec.setup["robot_id"])
            return self._record_station(rec, expected, phase, name, cap.image, cap.cloud,
                                        tcp_used, tcp_source)

    def put_station_upload(self, session_id: str, phase: str, name: str, *, image: bytes,
                           image_name: str, cloud: bytes, cloud_name: str, tcp,
                           if_match: int | None, units: str = "mm") -> dict:
        from calib_core.formats import load_cloud, load_image

        _check_station_name(name)
        with self._session(session_id, if_match) as rec:
            expected = rec.revision
            self._precheck_station(rec, phase)
            if tcp is None:
                tcp_used, tcp_source = self.robot.require(rec.setup["robot_id"])
            else:
                tcp_used, tcp_source = check_point3(tcp, name="tcp"), "typed"
            self._check_move(rec, phase, name, tcp_used)
            # arrays: decoded by the route's worker (backend/upload_parsing.py); bytes: here
            img = image if isinstance(image, np.ndarray) else load_image(
                image, name=image_name or "image.png")
            cld = cloud if isinstance(cloud, np.ndarray) else load_cloud(
                cloud, name=cloud_name or "cloud.npy", units=units,
                image_shape=img.shape[:2]).xyz
            if phase == "verification":
                self._start_verification(rec)
            return self._record_station(rec, expected, phase, name, img, cld, tcp_used,
                                        tcp_source)

    def _precheck_station(self, rec: SessionRec, phase: str) -> None:
        if phase == "calibration":
            state = wf.State(rec.state)
            if state is wf.State.TOUCHING or state is wf.State.ACCEPTED:
                self._advance(rec, wf.Event.STATION)
        else:
            self._advance(rec, wf.Event.VERIFICATION_DATA_DONE)

    def _check_move(self, rec: SessionRec, phase: str, name: str, tcp) -> list[dict]:
        """Refuse a move shorter than min_move_mm from P0; return off-axis warnings (sentences)."""
        if phase != "calibration":
            return []
        s = self.settings
        stations = self._fresh(rec.stations)
        tcp = np.asarray(tcp, float)
        warnings = []
        ref_name = "P0" if name != "P0" else None
        refs = ([ref_name] if ref_name and ref_name in stations
                else [n for n in stations if n != name])
        for ref in refs:
            d = tcp - np.asarray(stations[ref].tcp, float)
            length = float(np.linalg.norm(d))
            if length < s.min_move_mm:
                raise Unprocessable(
                    f"station {name} is only {length:.1f} mm from {ref}: a move shorter than "
                    f"{s.min_move_mm:g} mm cannot determine the rotation",
                    code="move_too_short",
                    hint=f"move the gantry ~{wf.SUGGESTED_MOVE_MM:.0f} mm from {ref} "
                    "(keeping the whole board in view) and capture again",
                    message_code="err_move_too_short",
                    params={"station": name, "reference": ref, "mm": f"{length:.1f}",
                            "min": f"{s.min_move_mm:g}"},
                    hint_items=[sentence("hint_move_more", "", reference=ref,
                                         mm=f"{wf.SUGGESTED_MOVE_MM:.0f}")],
                    station=name, reference=ref, move_mm=length,
                )
        if name in wf.STATION_AXIS and "P0" in stations:
            axis = wf.STATION_AXIS[name]
            d = tcp - np.asarray(stations["P0"].tcp, float)
            cos = abs(d[axis]) / max(np.linalg.norm(d), 1e-12)
            angle = math.degrees(math.acos(min(1.0, cos)))
            if angle > s.max_axis_deviation_deg:
                move = np.round(d, 1).tolist()
                warnings.append(sentence(
                    "move_off_axis",
                    f"{name} moved {angle:.0f}° away from base {'XYZ'[axis]} "
                    f"(move {move} mm): the paper's method expects a move "
                    f"along {'XYZ'[axis]} only (the lsq solver copes)",
                    station=name, deg=f"{angle:.0f}", axis="XYZ"[axis], move=str(move)))
        return warnings

    def _timed_analysis(self, station: Station, board: Board, lift: str,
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
            raise Unprocessable(
                f"station {name}: the analysis of this capture (grid detection and 3D lifting) "
                f"did not finish within the {limit:g} s limit and was stopped",
                code="analysis_timeout",
                message_code="err_analysis_timeout",
                params={"station": name, "s": f"{limit:g}"},
                hint_items=[sentence("hint_analysis_timeout", "")],
                hint="capture again; if it happens again with the same scene, download the "
                "session bundle and report it (the detector should answer in well under a "
                "second) — meanwhile check that the whole board is in view and evenly lit",
                station=name, timeout_s=limit,
            ) from None

    def _analyse(self, rec, phase, name, image, cloud, tcp):
        station = Station(name, tcp, cloud, image)
        analysis = self._timed_analysis(station, self._board(rec), rec.setup["lift"])
        det = analysis.detection
        if not det.found:
            hint = det.hint or "capture again with the whole board in view"
            hint_items = [sentence(p["code"], "", **p["params"])
                          for p in getattr(det, "hint_parts", None) or []] or (
                [sentence("text", det.hint)] if det.hint else [sentence("hint_whole_board", "")])
            if phase == "calibration" and name != "P0" and "P0" in rec.stations:
                hint += (" — if P0 was found, the move may have taken the board out of view: "
                         "move less far")
                hint_items.append(sentence("hint_move_less", ""))
            reason = (sentence(det.reason_code, det.reason, **det.reason_params)
                      if getattr(det, "reason_code", "") else sentence("text", det.reason))
            raise Unprocessable(
                f"station {name}: the circle grid was not found: {det.reason}",
                code="grid_not_found", hint=hint, station=name,
                message_code="err_grid_not_found", params={"station": name, "reason": reason},
                hint_items=hint_items,
                detection=jsonable(det.to_dict()),
            )
        if analysis.valid_fraction < self.settings.min_valid_fraction:
            raise Unprocessable(
                f"station {name}: only {analysis.valid_fraction:.0%} of the cloud points on the "
                "board are valid",
                code="too_few_valid_points",
                hint="check exposure and that the board is within the camera's working range, "
                "then capture again",
                message_code="err_low_valid_fraction",
                params={"station": name, "percent": f"{analysis.valid_fraction:.0%}"},
                hint_items=[sentence("hint_exposure_range", "")],
                station=name, valid_fraction=analysis.valid_fraction,
            )
        if analysis.circles_found < 3:
            raise Unprocessable(
                f"station {name}: only {analysis.circles_found} circles have a valid 3D point",
                code="too_few_valid_points", hint="fill the holes in the cloud (exposure) and "
                "capture again", message_code="err_too_few_3d",
                params={"station": name, "n": str(analysis.circles_found)},
                hint_items=[sentence("hint_fill_holes", "")], station=name,
                circles_found=analysis.circles_found,
            )
        warnings = list(getattr(analysis, "warning_items", None)
                        or [sentence("text", w) for w in analysis.warnings])
        c = det.centres_px
        h, w = cloud.shape[:2]
        margin = float(np.min(np.concatenate([c[:, 0], c[:, 1], w - 1 - c[:, 0],
                                              h - 1 - c[:, 1]])))
        edge = self.settings.edge_margin_px + 0.5 * float(det.diameter_px or 0.0)
        if margin < edge:
            warnings.append(sentence(
                "board_near_edge",
                f"station {name}: the board is {margin:.0f} px from the image edge: a longer "
                "move in that direction would take it out of view",
                station=name, px=f"{margin:.0f}"))
        return station, analysis, warnings

    def _record_station(self, rec, expected, phase, name, image, cloud, tcp, tcp_source):
        tcp = check_point3(tcp, name=f"station {name} tcp")
        move_warnings = self._check_move(rec, phase, name, tcp)
        try:
            station, analysis, warnings = self._analyse(rec, phase, name, image, cloud, tcp)
        except Unprocessable as e:  # show the operator what the camera saw
            e.fields["image_url"] = self.failed_captures.remember(rec.id, phase, name, image)
            e.fields["image_size"] = [int(cloud.shape[1]), int(cloud.shape[0])]
            raise
        self.failed_captures.forget(rec.id, phase)
        stations = rec.stations_of(phase)
        redone = name in stations
        fresh = set(self._fresh(stations)) | {name}
        if phase == "calibration":
            event = wf.station_event(fresh)
        else:
            event = wf.verification_event(set(self._fresh(rec.verification_touches)),
                                          len(fresh))
        new_state = self._advance(rec, event)
        # blobs first (fsynced), then the row that names them
        image_blob = self.store.put_blob(npy_bytes(station.image)) \
            if station.image is not None else None
        cloud_blob = self.store.put_blob(npy_bytes(station.cloud))
        summary = analysis.to_dict()
        summary.pop("centres_cam", None)
        summary["centres_cam"] = jsonable(analysis.centres_cam)
        summary["warning_items"] = move_warnings + warnings
        summary["warnings"] = [w["message"] for w in summary["warning_items"]]
        seq = max([s.seq for s in stations.values()], default=0) + 1
        stations[name] = StationRec(
            name=name, tcp=[float(v) for v in tcp], tcp_source=tcp_source,
            image_blob=image_blob, cloud_blob=cloud_blob, height=int(cloud.shape[0]),
            width=int(cloud.shape[1]), summary=jsonable(summary), recorded_at=time.time(),
            seq=seq,
        )
        self._remember(self._analysis_key(rec, stations[name], rec.setup["lift"]), analysis)
        became = self._mark_stale(
            rec, event, f"station {name} was redone" if redone else f"station {name} added",
            sentence("stale_station_redone" if redone else "stale_station_added", "",
                     station=name))
        if phase == "verification":
            rec.verification_started = True
        rec.state = new_state.value
        view, _ = self._save(rec, expected, f"{phase}_station", station=name)
        st = self._station_view(rec, stations[name], phase)
        return {**view, "station_result": st, "warnings": st["warnings"],
                "warning_items": st["warning_items"],
                "became_stale": became}

    def station_image_png(self, session_id: str, phase: str, name: str) -> bytes:
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(f"no session {session_id!r}", code="session_not_found",
                           **_no_session(session_id, hint=False))
        s = rec.stations_of(phase).get(name)
        if s is None or s.image_blob is None:
            raise NotFound(f"session {session_id} has no {phase} station {name!r}",
                           code="station_not_found", message_code="err_station_not_found",
                           params={"session_id": str(session_id), "phase": phase,
                                   "name": repr(name)})
        return encode_png(self._load_npy(s.image_blob))

    def _load_npy(self, blob: str) -> np.ndarray:
        return np.load(io.BytesIO(self.store.read_blob(blob)), allow_pickle=False)

    # ------------------------------------------------------------------ solve / verify
    def _core_session(self, rec: SessionRec, *, verification: bool,
                      captures: bool = True) -> Session:
        """The core Session of the fresh data; ``captures`` False: stations left out (the
        analyzer loads their blobs only on a cache miss)."""
        board = self._board(rec)
        s = Session(board=board, meta={"tolerance_mm": rec.setup["tolerance_mm"],
                                       "robot_id": rec.setup["robot_id"],
                                       "camera_id": rec.setup["camera_id"],
                                       "method": rec.setup["method"],
                                       "lift": rec.setup["lift"],
                                       "session_id": rec.id,
                                       **{k: rec.setup[k] for k in NOISE_SETTINGS
                                          if rec.setup.get(k) is not None}})
        if rec.setup.get("operator"):  # exports name who calibrated (a bundle: no null)
            s.meta["operator"] = rec.setup["operator"]

        def stations(d):
            return [Station(x.name, x.tcp, self._load_npy(x.cloud_blob),
                            self._load_npy(x.image_blob) if x.image_blob else None)
                    for x in self._fresh(d).values()]

        s.touches = [s.make_touch(t.base, corner=t.corner)
                     for t in sorted(self._fresh(rec.touches).values(), key=lambda t: t.corner)]
        if captures:
            s.stations = stations(rec.stations)
        if verification:
            s.verification_touches = [
                s.make_touch(t.base, corner=t.corner)
                for t in sorted(self._fresh(rec.verification_touches).values(),
                                key=lambda t: t.corner)]
            if captures:
                s.verification_stations = stations(rec.verification_stations)
        return s

    @staticmethod
    def _solve_options(rec: SessionRec) -> SolveOptions:
        """The options the stored result was solved with (``result.options.solve_options``;
        records from before SolveOptions: their method and lift — the corrections they applied
        are in the result itself)."""
        info = rec.result_info or {}
        stored = ((rec.result or {}).get("options") or {}).get("solve_options")
        return SolveOptions.from_dict(stored or {"method": info.get("method"),
                                                 "lift": info.get("lift")},
                                      method=rec.setup["method"], lift=rec.setup["lift"])

    def solve(self, session_id: str, body: dict, if_match: int | None) -> dict:
        with self._session(session_id, if_match) as rec:
            expected = rec.revision
            new_state = self._advance(rec, wf.Event.SOLVE)
            options = SolveOptions.from_dict(body, method=rec.setup["method"],
                                             lift=rec.setup["lift"])
            method, lift = options.method, options.lift
            session = self._core_session(rec, verification=False, captures=False)
            analyses = self._station_analyses(rec, rec.stations, options)
            try:
                outcome = calibrate(session, options=options,
                                    tolerance_mm=rec.setup["tolerance_mm"], analyses=analyses)
            except InconsistentDataError as e:  # 422 naming the mistake, with the fix's route
                e.fields["fix"] = fixes.offered_fix(
                    rec, self._consistency.report(rec, self._board(rec)))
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
            became = self._mark_stale(rec, wf.Event.SOLVE, f"re-solved with {method}/{lift}",
                                      sentence("stale_resolved", "", method=method, lift=lift))
            rec.stale = [x for x in rec.stale if x["what"] != "result"]
            # verification data taken after an earlier solve stays valid (same board poses)
            if new_state is wf.State.SOLVED and not self._fresh(rec.verification_touches) \
                    and not self._fresh(rec.verification_stations):
                rec.verification_started = False
            rec.state = new_state.value
            view, _ = self._save(rec, expected, "solved", method=method, lift=lift)
            return {**view, "warnings": rec.result.get("warnings", []),
                    "became_stale": became}

    def verify(self, session_id: str, body: dict, if_match: int | None) -> dict:
        with self._session(session_id, if_match) as rec:
            expected = rec.revision
            state = wf.State(rec.state)
            # validate the state with either outcome before the (slower) computation
            self._advance(rec, wf.Event.VERIFY_PASS)
            tol = body.get("tolerance_mm")
            tol = float(rec.setup["tolerance_mm"] if tol is None else tol)
            if not (0 < tol <= 100):
                raise InvalidInputError("the tolerance must be more than 0 and at most 100 mm, "
                                    f"got {tol}",
                                        field="tolerance_mm", message_code="err_tolerance_range",
                                        params={"tol": str(tol)})
            session = self._core_session(rec, verification=True, captures=False)
            analyses = self._station_analyses(rec, rec.verification_stations,
                                              self._solve_options(rec))
            usable = [a for a in analyses if a.usable]
            result = None
            if usable:
                # the stored result's camera_to_commanded (cam2tool without corrections) on
                # the raw points, as /transform applies it (calib_core.pipeline)
                result = verify_analyses(result_from_dict(rec.result), session.board,
                                         session.verification_touches, analyses,
                                         tolerance_mm=tol)
            if result is None:
                raise Unprocessable("no verification station has a usable grid",
                                    code="degenerate_data",
                                    hint="capture a verification station with the board in view",
                                    message_code="err_no_usable_verification",
                                    hint_items=[sentence("hint_capture_verification",
                                                         "capture a verification station with "
                                                         "the board in view")])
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
            view, _ = self._save(rec, expected, "verified", passed=result.passed)
            return view

    def accept(self, session_id: str, body: dict, if_match: int | None) -> dict:
        with self._session(session_id, if_match) as rec:
            expected = rec.revision
            new_state = self._advance(rec, wf.Event.ACCEPT)
            name = body.get("name")
            if name is not None and self.store.find_calibration_by_name(name) is not None:
                raise Conflict(f"a calibration named {name!r} already exists",
                               code="name_taken", hint="choose another name", name=name,
                               message_code="err_name_taken", params={"name": repr(name)},
                               hint_items=[sentence("hint_choose_name", "choose another name")])
            if self.settings.require_operator and not (
                    (body.get("accepted_by") or rec.setup.get("operator") or "").strip()):
                raise InvalidInputError(
                    "who accepts this calibration is missing: this server records it",
                    field="accepted_by", message_code="err_accepted_by_required",
                    hint="type the name of who accepts it")
            v = rec.verification or {}
            cal = {
                "session_id": rec.id,
                "robot_id": rec.setup["robot_id"], "camera_id": rec.setup["camera_id"],
                "name": name, "accepted_by": body.get("accepted_by") or rec.setup["operator"],
                "method": rec.result_info["method"], "lift": rec.result_info["lift"],
                "cam2tool": rec.result["cam2tool"],
                "result": {**rec.result, "hand_over": self._hand_over(rec)},
                "verification": {k: v.get(k) for k in ("mean_mm", "rms_mm", "max_mm",
                                                       "tolerance_mm", "passed")}
                | {"points": len(v.get("points", []))},
            }
            rec.state = new_state.value
            view, cal_id = self._save(rec, expected, "accepted", calibration=cal)
        self._invalidate_calibrations()
        self.events.publish("calibration", rec.id, what="accepted", calibration_id=cal_id)
        return {**view, "calibration": self.calibration(cal_id)}

    # ------------------------------------------------------------------ stored outcome
    @staticmethod
    def _hand_over(rec: SessionRec) -> dict:
        """What an accepted calibration keeps beside its result to export it again unchanged:
        the solve options and time, the verification, board and people."""
        return {"solve_options": Service._solve_options(rec).to_dict(),
                "solved_at": rec.result_info.get("solved_at"),
                "verification": rec.verification if not rec.verification_stale else None,
                "board": rec.setup["board"],
                "meta": {k: rec.setup.get(k) for k in ("robot_id", "camera_id", "operator",
                                                        "tolerance_mm")}}

    def stored_calibration(self, session_id: str, *, report: bool = False) -> StoredCalibration:
        """The session's stored solve outcome (never solved again), for exports and reports.

        ``report``: also the captures and the station analyses (from the analyzer's cache) for
        the report's thumbnails and warnings.
        """
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(f"no session {session_id!r}", code="session_not_found",
                           hint="list the sessions with GET /api/v1/sessions",
                           **_no_session(session_id))
        if rec.result is None or rec.result_stale:
            stale = rec.result is not None
            raise Conflict(
                f"session {session_id}: its data changed after the solve, the solve result is "
                "stale" if stale else f"session {session_id} has no solve result yet",
                code="result_stale" if stale else "not_solved",
                hint="solve the session (POST …/solve), then export", session_id=session_id,
                message_code="err_result_stale" if stale else "err_not_solved",
                params={"session_id": str(session_id)},
                hint_items=[sentence("hint_solve_then_export",
                                     "solve the session (POST …/solve), then export")])
        session = self._core_session(rec, verification=True, captures=report)
        verification = rec.verification if not rec.verification_stale else None
        stations = v_stations = None
        if report:
            options = self._solve_options(rec)
            stations = self._station_analyses(rec, rec.stations, options)
            v_stations = self._station_analyses(rec, rec.verification_stations, options)
        outcome = stored_outcome(rec.result, verification, stations=stations,
                                 verification_stations=v_stations)
        return StoredCalibration(outcome, session, _utc(rec.result_info.get("solved_at")))

    def accepted_calibration(self, cal_id: int) -> StoredCalibration:
        """An accepted calibration as stored at acceptance (immutable), for its exports."""
        c = self.store.get_calibration(cal_id)
        if c is None:
            raise NotFound(f"no calibration {cal_id}", code="calibration_not_found",
                           hint="list them with GET /api/v1/calibrations",
                           **_no_calibration(cal_id))
        hand = (c.result or {}).get("hand_over") or {}
        board_d = hand.get("board")
        if board_d is None and c.session_id:  # accepted before hand_over existed
            rec = self.store.load_session(c.session_id)
            board_d = rec.setup["board"] if rec is not None else None
        meta = {"robot_id": c.robot_id, "camera_id": c.camera_id,
                "operator": c.accepted_by, **(hand.get("meta") or {}), "calibration_id": c.id}
        session = Session(board=Board.from_dict(board_d), meta=meta) if board_d else None
        outcome = stored_outcome(c.result, hand.get("verification"))
        return StoredCalibration(outcome, session, _utc(hand.get("solved_at") or c.accepted_at))

    def station_analysis(self, session_id: str, name: str, *,
                         lift: str = "plane") -> tuple[StationAnalysis, Board, tuple[int, int]]:
        """A fresh calibration station's analysis (the analyzer: cache or time-limited worker),
        its board and image size (w, h) px; None for the analysis if there is no such station.
        """
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(f"no session {session_id!r}", code="session_not_found",
                           hint="list the sessions with GET /api/v1/sessions",
                           **_no_session(session_id))
        board = self._board(rec)
        s = self._fresh(rec.stations).get(name)
        if s is None:
            return None, board, (0, 0)
        a = self._station_analyses(rec, {name: s}, SolveOptions(lift=lift))[0]
        return a, board, (s.width, s.height)

    # ------------------------------------------------------------------ bundles
    def export_bundle(self, session_id: str) -> bytes:
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(f"no session {session_id!r}", code="session_not_found",
                           **_no_session(session_id, hint=False))
        session = self._core_session(rec, verification=True)
        return bundle_to_zip_bytes(session)

    def import_bundle(self, data: bytes | Session, overrides: dict) -> dict:
        """A bundle's zip bytes, or the Session a worker read from them (upload_parsing)."""
        if isinstance(data, Session):
            session = data
        else:
            _check_zip(data, self.settings)
            session = read_bundle(data)
        meta = session.meta or {}
        body = {
            "board": session.board.to_dict(),
            "method": overrides.get("method") or meta.get("method") or "lsq",
            "lift": overrides.get("lift") or meta.get("lift") or "plane",
            "tolerance_mm": overrides.get("tolerance_mm") or meta.get("tolerance_mm") or 0.2,
            "robot_id": overrides.get("robot_id") or meta.get("robot_id"),
            "camera_id": overrides.get("camera_id") or meta.get("camera_id"),
            "operator": overrides.get("operator") or meta.get("operator"),
            "notes": "imported from a bundle",
        }
        if any(t.corner is None for t in session.touches + session.verification_touches):
            raise InvalidInputError(
                "the service records touches by corner (A–D); this bundle touches inner circles",
                hint="solve it offline with `gantrycal solve`",
                message_code="err_import_inner_circles", hint_code="hint_solve_offline",
            )
        _check_import_stations(session)
        created = self.create_session(body)
        sid = created["id"]
        try:
            for t in session.touches:
                self._import_touch(sid, "calibration", t)
            for s in session.stations:
                self._import_station(sid, "calibration", s)
            self.solve(sid, {}, None)
            if session.verification_touches and session.verification_stations:
                for t in session.verification_touches:
                    self._import_touch(sid, "verification", t)
                for s in session.verification_stations:
                    self._import_station(sid, "verification", s)
                return self.verify(sid, {}, None)
        except BaseException:
            self.store.delete_session(sid)  # a bundle that does not go through leaves nothing
            self.events.publish("session", sid, what="deleted", state=None, revision=None)
            self._collect_blobs()
            raise
        return self.get_session(sid)

    def _import_touch(self, sid, phase, t):
        with self._session(sid, None) as rec:
            self._record_touch(rec, rec.revision, self._board(rec), phase, t.corner, t.base,
                               "bundle")

    def _import_station(self, sid, phase, s):
        with self._session(sid, None) as rec:
            if phase == "calibration":
                self._check_move(rec, phase, s.name, s.tcp)
            self._record_station(rec, rec.revision, phase, s.name, s.image, s.cloud, s.tcp,
                                 "bundle")

    # ------------------------------------------------------------------ calibrations
    def calibration(self, cal_id: int) -> dict:
        c = self.store.get_calibration(cal_id) if _db_id(cal_id) else None
        if c is None:
            raise NotFound(f"no calibration {cal_id}", code="calibration_not_found",
                           hint="list them with GET /api/v1/calibrations",
                           **_no_calibration(cal_id))
        return jsonable(c.to_dict())

    def list_calibrations(self, robot_id=None, camera_id=None) -> list[dict]:
        out = []
        for c in self.store.list_calibrations(robot_id, camera_id):
            d = c.to_dict()
            d.pop("result")
            out.append(jsonable(d))
        return out

    def active_calibration(self, robot_id=None, camera_id=None) -> dict:
        cals = self.store.active_calibrations(robot_id, camera_id)
        if not cals:
            raise NotFound(
                "no active calibration" + _pair_text(robot_id, camera_id),
                code="no_active_calibration",
                hint="complete and accept a calibration session first",
                robot_id=robot_id, camera_id=camera_id, **_no_active(robot_id, camera_id),
                hint_items=[sentence("hint_accept_first",
                                     "complete and accept a calibration session first")],
            )
        if len(cals) > 1:
            raise Conflict(
                f"{len(cals)} robot/camera pairs have an active calibration",
                code="ambiguous_calibration",
                hint="name robot_id and camera_id",
                pairs=[[c.robot_id, c.camera_id] for c in cals],
                message_code="err_ambiguous_calibration", params={"n": str(len(cals))},
                hint_items=[sentence("hint_name_pair", "name robot_id and camera_id")],
            )
        return jsonable(cals[0].to_dict())

    def activate(self, cal_id: int) -> dict:
        c = self.store.activate_calibration(cal_id) if _db_id(cal_id) else None
        if c is None:
            raise NotFound(f"no calibration {cal_id}", code="calibration_not_found",
                           **_no_calibration(cal_id, hint=False))
        self._invalidate_calibrations()
        self.events.publish("calibration", c.session_id, what="activated", calibration_id=c.id)
        return jsonable(c.to_dict())

    def _invalidate_calibrations(self) -> None:
        with self._cal_lock:
            self._cal_gen += 1
            self._cal_cache.clear()

    def transform_calibration(self, robot_id, camera_id, calibration_id, calibration_name):
        """(id, robot_id, camera_id, camera_to_commanded (4, 4)) for /transform, cached (only
        while the store reports every change: :attr:`Store.caching_safe`).

        The stored run-time map of the calibration (cam2tool without corrections)."""
        key = (robot_id, camera_id, calibration_id, calibration_name)
        if self.store.changed_elsewhere():  # e.g. `gantrycal registry activate` on SQLite
            self._invalidate_calibrations()
        with self._cal_lock:
            hit = self._cal_cache.get(key)
            gen = self._cal_gen
        if hit is not None:
            return hit
        if calibration_id is not None:
            c = self.store.get_calibration(calibration_id) if _db_id(calibration_id) else None
            if c is None:
                raise NotFound(f"no calibration {calibration_id}", code="calibration_not_found",
                               hint="list them with GET /api/v1/calibrations",
                               **_no_calibration(calibration_id))
        elif calibration_name is not None:
            c = self.store.find_calibration_by_name(calibration_name)
            if c is None:
                raise NotFound(f"no calibration named {calibration_name!r}",
                               code="calibration_not_found",
                               hint="list them with GET /api/v1/calibrations",
                               message_code="err_calibration_name_not_found",
                               params={"name": repr(calibration_name)},
                               hint_items=[_HINT_LIST_CALIBRATIONS])
        else:
            d = self.active_calibration(robot_id, camera_id)
            c = self.store.get_calibration(d["id"])
        m = np.asarray((c.result or {}).get("camera_to_commanded", c.cam2tool), float)
        hit = (c.id, c.robot_id, c.camera_id, m)
        with self._cal_lock:
            if gen == self._cal_gen and self.store.caching_safe:
                self._cal_cache[key] = hit
        return hit


def _utc(t: float | None) -> datetime | None:
    return None if t is None else datetime.fromtimestamp(float(t), UTC)


def view_touch(t: TouchRec) -> dict:
    return {"corner": t.corner, "base": t.base, "source": t.source,
            "recorded_at": t.recorded_at, "stale": t.stale, "warnings": t.warnings,
            "warning_items": _touch_items(t)}


_HINT_LIST_CALIBRATIONS = sentence("hint_list_calibrations",
                                   "list them with GET /api/v1/calibrations")


def _no_session(session_id, hint: bool = True) -> dict:
    """message_code/params (and the hint's sentence) of "no session 'x'"."""
    out = {"message_code": "err_no_session", "params": {"session_id": repr(session_id)}}
    if hint:
        out["hint_items"] = [sentence("hint_list_sessions",
                                      "list the sessions with GET /api/v1/sessions")]
    return out


def _no_calibration(cal_id, hint: bool = True) -> dict:
    out = {"message_code": "err_calibration_not_found", "params": {"id": str(cal_id)}}
    if hint:
        out["hint_items"] = [_HINT_LIST_CALIBRATIONS]
    return out


def _no_active(robot_id, camera_id) -> dict:
    """The sentence of "no active calibration[ for robot 'r'[ and camera 'c']]"."""
    params = {}
    if robot_id:
        params["robot"] = repr(robot_id)
    if camera_id:
        params["camera"] = repr(camera_id)
    code = "err_no_active_calibration" + ("_robot" if robot_id else "") + \
        ("_camera" if camera_id else "")
    return {"message_code": code, "params": params}


def _pair_text(robot_id, camera_id) -> str:
    parts = [f"robot {robot_id!r}" if robot_id else "", f"camera {camera_id!r}" if camera_id
             else ""]
    parts = [p for p in parts if p]
    return (" for " + " and ".join(parts)) if parts else ""


def _db_id(value) -> bool:
    """An id the database can hold (SQLite integers are 64-bit): larger ones exist nowhere."""
    return isinstance(value, int) and 0 <= value < 2**63


def _check_choice(name: str, value, choices) -> None:
    check_choice(name, value, choices)


def _check_station_name(name: str) -> None:
    ok = 1 <= len(name) <= 32 and all(ch.isalnum() or ch in "_-" for ch in name)
    if not ok:
        raise InvalidInputError(
            f"station name {name!r} is not allowed",
            hint="1–32 letters, digits, '_' or '-' (P0, PX, PY, S3, V1, ...)", station=name,
            message_code="err_station_name", params={"name": repr(name)},
            hint_code="hint_station_name",
        )


def _check_import_stations(session: Session) -> None:
    """The station route's name rule, and the wizard's P0/PX/PY, before anything is stored."""
    for s in session.stations + session.verification_stations:
        _check_station_name(s.name)
    names = [s.name for s in session.stations]
    missing = [n for n in wf.REQUIRED_STATIONS if n not in names]
    if missing:
        shown = ", ".join(names[:8]) + (", …" if len(names) > 8 else "")
        raise InvalidInputError(
            f"the service's wizard needs calibration stations named P0, PX and PY; this "
            f"bundle has {shown} (missing {', '.join(missing)})",
            hint="rename them in session.json (P0 = start, PX = moved along base X, PY = "
            "moved along base Y), or solve the bundle offline with `gantrycal solve`",
            field="calibration.stations", missing=missing,
            message_code="err_import_station_roles",
            params={"names": shown, "missing": ", ".join(missing)},
            hint_code="hint_import_station_roles")


def _check_zip(data: bytes, settings: Settings) -> None:
    """Cheap guard before the core reads it: size caps (the core checks paths and ratios)."""
    if len(data) > settings.max_bundle_bytes:
        raise PayloadTooLarge(f"bundle of {len(data)} bytes is over the "
                              f"{settings.max_bundle_bytes} byte limit", code="too_large",
                              message_code="err_bundle_upload_over",
                              params={"n": str(len(data)),
                                      "limit": str(settings.max_bundle_bytes)})
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise InvalidInputError("the upload is not a zip file",
                                hint="export a bundle with GET /sessions/{id}/bundle or "
                                "`gantrycal simulate`", message_code="err_upload_not_zip",
                                hint_code="hint_export_bundle",
                                hint_params={"endpoint": "GET /sessions/{id}/bundle",
                                             "command": "`gantrycal simulate`"}) from None
    total = sum(i.file_size for i in zf.infolist())
    if total > settings.max_bundle_uncompressed_bytes:
        raise PayloadTooLarge(
            f"bundle expands to {total} bytes, over the "
            f"{settings.max_bundle_uncompressed_bytes} byte limit", code="too_large",
            message_code="err_bundle_upload_expands",
            params={"n": str(total), "limit": str(settings.max_bundle_uncompressed_bytes)})


def _item(check: dict) -> dict:
    """A touch-check dict as a sentence (its code and params, if the core gave them)."""
    return sentence(check.get("code") or "text", check["message"], **(check.get("params") or {}))


def _touch_items(t: TouchRec) -> list[dict]:
    """A touch's warnings as sentences (records from before sentences existed: text only)."""
    return t.warning_items or [sentence("text", w) for w in t.warnings]
