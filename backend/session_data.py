"""Session data: create/delete sessions, corner touches, station captures, staleness, fixes.

The records a calibration is made from. A touch or station is checked when it arrives
(state, board geometry, move length, detection, valid points) and what it makes stale is
marked (:func:`mark_stale`); the consistency analysis' fixes are applied here too.
"""

from __future__ import annotations

import math
import time
import uuid
from typing import TYPE_CHECKING

import numpy as np

from calib_core.board import Board
from calib_core.errors import InvalidInputError
from calib_core.formats.images import encode_png
from calib_core.jsonable import jsonable
from calib_core.messages import sentence, untranslated
from calib_core.options import DEFAULT_TOLERANCE_MM, LIFTS, METHODS, PLANS, check_choice
from calib_core.pipeline import NOISE_SETTINGS, check_touches
from calib_core.session import Session, Station
from calib_core.values import Point3, check_point3
from calib_core.verify import check_tolerance_mm

from . import fixes
from . import workflow as wf
from .analyzer import Analyzer
from .config import Settings
from .errors import Conflict, NotFound, Unprocessable
from .failed_captures import FailedCaptures
from .records import SessionRecords, no_session
from .session_view import SessionView, board_of, fresh, station_view, touch_view
from .sim_rig import SimulatedRig
from .sources import CameraSource, RobotTcp
from .staging import npy_bytes
from .store import SessionRec, StationRec, TouchRec

if TYPE_CHECKING:
    from .bundle_prep import StagedCapture


def mark_stale(rec: SessionRec, event: wf.Event, reason: str,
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
                          "reason_item": reason_item or untranslated(reason)})
    return became


class SessionData:
    """The session data operations (no HTTP): what routers and OPC UA call to record data."""

    def __init__(self, settings: Settings, records: SessionRecords, views: SessionView,
                 analyzer: Analyzer, camera: CameraSource, robot: RobotTcp,
                 sim: SimulatedRig | None, failed_captures: FailedCaptures) -> None:
        self.settings = settings
        self.records = records
        self.store = records.store
        self.events = records.events
        self.views = views
        self.consistency = views.consistency
        self.analyzer = analyzer
        self.camera = camera
        self.robot = robot
        self.sim = sim
        self.failed_captures = failed_captures

    # ------------------------------------------------------------------ sessions
    def create_session(self, body: dict, *, from_bundle: bool = False) -> dict:
        """A new session. ``from_bundle``: an import keeps the operator its bundle names, or
        none (accepting it then needs ``accepted_by``)."""
        board_d = body.get("board")
        if board_d is None:
            board = self.sim.board if self.sim is not None else Board()
        else:
            board = Board.from_dict(board_d)
        method = body.get("method") or METHODS[0]
        lift = body.get("lift") or LIFTS[0]
        _check_choice("method", method, METHODS)
        _check_choice("lift", lift, LIFTS)
        plan = body.get("plan") or PLANS[0]
        _check_choice("plan", plan, PLANS)
        tol = check_tolerance_mm(body.get("tolerance_mm") or DEFAULT_TOLERANCE_MM)
        if (self.settings.require_operator and not from_bundle
                and not (body.get("operator") or "").strip()):
            raise InvalidInputError(
                field="operator", message_code="err_operator_required",
                hint_items=[sentence("hint_operator_type")])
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
        if from_bundle and body.get("bundle_name"):  # the uploaded zip/folder, for the list
            rec.setup["bundle_name"] = str(body["bundle_name"])
        rec.importing = from_bundle  # until the import's last write (backend/bundles.py)
        self.store.create_session(rec)
        view = self.views.view(rec)
        items = []
        if self.sim is not None and board != self.sim.board:
            items.append(sentence(
                "board_differs_from_sim"))
        self.events.publish("session", rec.id, what="created", state=rec.state,
                            revision=rec.revision, next_action=view["next_action"])
        return {**view, "warnings": [w["message"] for w in items], "warning_items": items}

    def get_session(self, session_id: str) -> dict:
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(code="session_not_found",
                           session_id=session_id, **no_session(session_id))
        return self.views.view(rec)

    def list_sessions(self) -> list[dict]:
        return self.store.list_sessions()

    def delete_session(self, session_id: str, if_match: int | None) -> dict:
        with self.records.session(session_id, if_match) as rec:
            self.store.delete_session(rec.id)
        self.records.forget(session_id)
        self.events.publish("session", session_id, what="deleted", state=None, revision=None)
        self.records.collect_blobs()
        return {"deleted": session_id}

    # ------------------------------------------------------------------ fixes
    def apply_fix(self, session_id: str, code: str, if_match: int | None) -> dict:
        """Apply the fix the consistency analysis offers now for mistake ``code``."""
        with self.records.session(session_id, if_match) as rec:
            expected = rec.revision
            self._precheck(rec, "calibration")
            offered = fixes.offered_fix(rec, self.consistency.report(rec, board_of(rec)))
            if offered is None or offered["code"] != code:
                raise Conflict(
                    code="fix_not_offered", message_code="err_fix_not_offered",
                    params={"code": code}, hint_items=[sentence(
                        "hint_reload_consistency")],
                    offered=None if offered is None else offered["code"])
            fixes.apply(rec, offered, self.store)
            became = mark_stale(rec, wf.Event.STATIONS_DONE, f"fix {code} applied",
                                      sentence("stale_fix_applied", mistake=code))
            view, _ = self.records.save(rec, expected, "fix_applied", code=code)
            return {**view, "fix_applied": rec.fixes_applied[-1], "became_stale": became}

    # ------------------------------------------------------------------ touches
    def put_touch(self, session_id: str, phase: str, corner: str, body: dict,
                  if_match: int | None) -> dict:
        corner = str(corner).upper()
        if corner not in wf.CORNERS:
            raise InvalidInputError(corner=corner, message_code="err_unknown_corner",
                                    params={"corner": repr(corner)}, hint_code="hint_corners")
        with self.records.session(session_id, if_match) as rec:
            expected = rec.revision
            board = board_of(rec)
            # state check before touching the robot: a refused touch must not move the sim
            self._precheck(rec, phase)
            if body.get("from_robot") and body.get("base") is not None:
                raise InvalidInputError(message_code="err_touch_base_and_robot")
            if phase == "verification" and (body.get("from_robot")
                                            or body.get("base") is not None):
                self._start_verification(rec)
            if body.get("from_robot"):
                if self.sim is not None:
                    base, source = self.sim.touch(corner), "sim"
                else:
                    base, source = self.robot.require(rec.setup["robot_id"])
            elif body.get("base") is not None:
                base, source = body["base"], "typed"  # a Point3 of the HTTP model
            else:
                raise InvalidInputError(
                    field="base", message_code="err_touch_no_base", params={"corner": corner},
                )
            # the touch's one validation (a Point3 of the HTTP model passes as it is)
            base = check_point3(base, name=f"touch {corner}", label=sentence(
                "touch_name", corner=corner))
            return self.record_touch(rec, expected, board, phase, corner, base, source)

    def _precheck(self, rec: SessionRec, phase: str) -> None:
        """Raise the 409 of the data event this phase would send, before any side effect."""
        if phase == "calibration":
            if rec.state == wf.State.ACCEPTED.value:
                self.records.advance(rec, wf.Event.TOUCHES_DONE)
        else:
            self.records.advance(rec, wf.Event.VERIFICATION_DATA_DONE)

    def _start_verification(self, rec: SessionRec) -> None:
        """First verification data after a solve: the board is moved (the sim does it)."""
        if not rec.verification_started and self.sim is not None:
            self.sim.move_board()
            self.events.publish("sim", None, what="board_moved")

    def record_touch(self, rec, expected, board, phase, corner, base, source) -> dict:
        touches = rec.touches_of(phase)
        touches[corner] = TouchRec(corner, [float(v) for v in base], source, time.time())
        fresh_corners = fresh(touches)
        if phase == "calibration":
            event = wf.touch_event(set(fresh_corners))
        else:
            event = wf.verification_event(set(fresh_corners),
                                          len(fresh(rec.verification_stations)))
        new_state = self.records.advance(rec, event)
        became = mark_stale(rec, event, f"touch {corner} was redone",
                                  sentence("stale_touch_redone", corner=corner))
        if phase == "verification":
            rec.verification_started = True
        # immediate check: the touches against the board geometry, from two corners on
        core_touches = [Session(board=board).make_touch(Point3.restore(t.base), corner=t.corner)
                        for t in fresh(touches).values()]
        checks = jsonable(check_touches(board, core_touches))
        rec.touch_checks[phase] = checks
        items = [_item(c) for c in checks if not c.get("ok", True)]
        for k, t in fresh(touches).items():  # every touch: a new one can clear another
            t.warning_items = [_item(c) for c in checks if c["corner"] == k
                               and not c.get("ok", True)]
            t.warnings = [w["message"] for w in t.warning_items]
        if phase == "verification" and corner in fresh(rec.touches):
            moved = float(np.linalg.norm(np.asarray(base, float)
                                         - np.asarray(rec.touches[corner].base, float)))
            if moved < self.settings.board_moved_min_mm:
                items.append(sentence(
                    "board_not_moved",
                    corner=corner, mm=f"{moved:.2f}"))
        if phase == "calibration" and any(
                i.stale for i in [*rec.verification_touches.values(),
                                  *rec.verification_stations.values()]) and became:
            items.append(sentence(
                "verification_stale"))
        rec.state = new_state.value
        view, _ = self.records.save(rec, expected, f"{phase}_touch", corner=corner)
        return {**view, "touch": touch_view(touches[corner]),
                "warnings": [w["message"] for w in items], "warning_items": items,
                "became_stale": became}

    # ------------------------------------------------------------------ stations
    def put_station_capture(self, session_id: str, phase: str, name: str, body: dict,
                            if_match: int | None) -> dict:
        _check_station_name(name)
        with self.records.session(session_id, if_match) as rec:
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
                self.check_move(rec, phase, name, planned)
            if phase == "verification":
                self._start_verification(rec)
            cap = self.camera.capture(tcp, file=body.get("file"))
            tcp_used, tcp_source = cap.tcp, cap.tcp_source
            if tcp_used is None:
                tcp_used, tcp_source = self.robot.require(rec.setup["robot_id"])
            return self.record_station(rec, expected, phase, name, cap.image, cap.cloud,
                                        tcp_used, tcp_source)

    def put_station_upload(self, session_id: str, phase: str, name: str, *, image: bytes,
                           image_name: str, cloud: bytes, cloud_name: str, tcp,
                           if_match: int | None, units: str = "mm") -> dict:
        from calib_core.formats import load_cloud, load_image

        _check_station_name(name)
        with self.records.session(session_id, if_match) as rec:
            expected = rec.revision
            self._precheck_station(rec, phase)
            if tcp is None:
                tcp_used, tcp_source = self.robot.require(rec.setup["robot_id"])
            else:
                tcp_used, tcp_source = check_point3(tcp, name="tcp"), "typed"
            self.check_move(rec, phase, name, tcp_used)
            # arrays: decoded by the route's worker (backend/upload_parsing.py); bytes: here
            img = image if isinstance(image, np.ndarray) else load_image(
                image, name=image_name or "image.png")
            cld = cloud if isinstance(cloud, np.ndarray) else load_cloud(
                cloud, name=cloud_name or "cloud.npy", units=units,
                image_shape=img.shape[:2]).xyz
            if phase == "verification":
                self._start_verification(rec)
            return self.record_station(rec, expected, phase, name, img, cld, tcp_used,
                                        tcp_source)

    def precheck_station_upload(self, session_id: str, phase: str, name: str,
                                if_match: int | None) -> None:
        """The checks of :meth:`put_station_upload` that need no body (name, session,
        revision, state), so that a refused upload is answered before its body is read."""
        _check_station_name(name)
        rec = self.records.peek(session_id, if_match)
        self._precheck_station(rec, phase)

    def _precheck_station(self, rec: SessionRec, phase: str) -> None:
        if phase == "calibration":
            state = wf.State(rec.state)
            if state is wf.State.TOUCHING or state is wf.State.ACCEPTED:
                self.records.advance(rec, wf.Event.STATION)
        else:
            self.records.advance(rec, wf.Event.VERIFICATION_DATA_DONE)

    def check_move(self, rec: SessionRec, phase: str, name: str, tcp) -> list[dict]:
        """Refuse a move shorter than min_move_mm from P0; return off-axis warnings (sentences)."""
        if phase != "calibration":
            return []
        s = self.settings
        stations = fresh(rec.stations)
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
                    code="move_too_short",
                    message_code="err_move_too_short",
                    params={"station": name, "reference": ref, "mm": f"{length:.1f}",
                            "min": f"{s.min_move_mm:g}"},
                    hint_items=[sentence("hint_move_more", reference=ref,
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
                    station=name, deg=f"{angle:.0f}", axis="XYZ"[axis], move=str(move)))
        return warnings

    def _analyse(self, rec, phase, name, image, cloud, tcp):
        station = Station(name, tcp, cloud, image)
        analysis = self.analyzer.timed(station, board_of(rec), rec.setup["lift"])
        return station, analysis, self._accept_analysis(rec, phase, name, analysis,
                                                        cloud.shape[:2])

    def _accept_analysis(self, rec, phase, name, analysis, shape) -> list[dict]:
        """A capture's analysis as the wizard accepts it (grid found, enough valid 3D points)
        or refuses it (coded 422 with what to redo); its warnings. ``shape``: (h, w) px."""
        det = analysis.detection
        if not det.found:
            hint_items = [sentence(p["code"], **p["params"])
                          for p in getattr(det, "hint_parts", None) or []] or (
                [untranslated(det.hint)] if det.hint else [sentence("hint_whole_board")])
            if phase == "calibration" and name != "P0" and "P0" in rec.stations:
                hint_items.append(sentence("hint_move_less"))
            reason = (sentence(det.reason_code, **det.reason_params)
                      if getattr(det, "reason_code", "") else untranslated(det.reason))
            raise Unprocessable(
                code="grid_not_found", station=name,
                message_code="err_grid_not_found", params={"station": name, "reason": reason},
                hint_items=hint_items,
                detection=jsonable(det.to_dict()),
            )
        if analysis.valid_fraction < self.settings.min_valid_fraction:
            raise Unprocessable(
                code="too_few_valid_points",
                message_code="err_low_valid_fraction",
                params={"station": name, "percent": f"{analysis.valid_fraction:.0%}"},
                hint_items=[sentence("hint_exposure_range")],
                station=name, valid_fraction=analysis.valid_fraction,
            )
        if analysis.circles_found < 3:
            raise Unprocessable(
                code="too_few_valid_points", message_code="err_too_few_3d",
                params={"station": name, "n": str(analysis.circles_found)},
                hint_items=[sentence("hint_fill_holes")], station=name,
                circles_found=analysis.circles_found,
            )
        warnings = list(getattr(analysis, "warning_items", None)
                        or [untranslated(w) for w in analysis.warnings])
        c = det.centres_px
        h, w = shape
        margin = float(np.min(np.concatenate([c[:, 0], c[:, 1], w - 1 - c[:, 0],
                                              h - 1 - c[:, 1]])))
        edge = self.settings.edge_margin_px + 0.5 * float(det.diameter_px or 0.0)
        if margin < edge:
            warnings.append(sentence(
                "board_near_edge",
                station=name, px=f"{margin:.0f}"))
        return warnings

    def record_station(self, rec, expected, phase, name, image, cloud, tcp, tcp_source, *,
                       staged: StagedCapture | None = None):
        """A capture recorded: checked, analysed, its blobs stored, the row saved. ``staged``:
        a bundle station a worker analysed and wrote as blob files (``image``/``cloud`` None)."""
        tcp = check_point3(tcp, name=f"station {name} tcp")
        move_warnings = self.check_move(rec, phase, name, tcp)
        if staged is not None:
            staged.raise_error()
            analysis = staged.analysis
            warnings = self._accept_analysis(rec, phase, name, analysis,
                                             (staged.height, staged.width))
            height, width = staged.height, staged.width
        else:
            try:
                station, analysis, warnings = self._analyse(rec, phase, name, image, cloud, tcp)
            except Unprocessable as e:  # show the operator what the camera saw
                e.fields["image_url"] = self.failed_captures.remember(rec.id, phase, name,
                                                                      image)
                e.fields["image_size"] = [int(cloud.shape[1]), int(cloud.shape[0])]
                raise
            self.failed_captures.forget(rec.id, phase)
            height, width = cloud.shape[:2]
        stations = rec.stations_of(phase)
        redone = name in stations
        fresh_names = set(fresh(stations)) | {name}
        if phase == "calibration":
            event = wf.station_event(fresh_names)
        else:
            event = wf.verification_event(set(fresh(rec.verification_touches)),
                                          len(fresh_names))
        new_state = self.records.advance(rec, event)
        # blobs first (fsynced), then the row that names them
        if staged is not None:
            image_blob = (self.store.adopt_blob(staged.staged_file(staged.image_blob))
                          if staged.image_blob else None)
            cloud_blob = self.store.adopt_blob(staged.staged_file(staged.cloud_blob))
        else:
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
            image_blob=image_blob, cloud_blob=cloud_blob, height=int(height),
            width=int(width), summary=jsonable(summary), recorded_at=time.time(),
            seq=seq,
        )
        self.analyzer.remember(self.analyzer.key(rec, stations[name], rec.setup["lift"]), analysis)
        became = mark_stale(
            rec, event, f"station {name} was redone" if redone else f"station {name} added",
            sentence("stale_station_redone" if redone else "stale_station_added", station=name))
        if phase == "verification":
            rec.verification_started = True
        rec.state = new_state.value
        view, _ = self.records.save(rec, expected, f"{phase}_station", station=name)
        st = station_view(rec, stations[name], phase)
        return {**view, "station_result": st, "warnings": st["warnings"],
                "warning_items": st["warning_items"],
                "became_stale": became}

    def station_image_png(self, session_id: str, phase: str, name: str) -> bytes:
        rec = self.store.load_session(session_id)
        if rec is None:
            raise NotFound(code="session_not_found",
                           **no_session(session_id, hint=False))
        s = rec.stations_of(phase).get(name)
        if s is None or s.image_blob is None:
            raise NotFound(code="station_not_found", message_code="err_station_not_found",
                           params={"session_id": str(session_id), "phase": phase,
                                   "name": repr(name)})
        return encode_png(self.records.load_npy(s.image_blob))


def _check_choice(name: str, value, choices) -> None:
    check_choice(name, value, choices)


def _check_station_name(name: str) -> None:
    ok = 1 <= len(name) <= 32 and all(ch.isalnum() or ch in "_-" for ch in name)
    if not ok:
        raise InvalidInputError(
            station=name,
            message_code="err_station_name", params={"name": repr(name)},
            hint_code="hint_station_name",
        )


def _item(check: dict) -> dict:
    """A touch-check dict as a sentence (its code and params, if the core gave them)."""
    if check.get("code"):
        return sentence(check["code"], **(check.get("params") or {}))
    return untranslated(check["message"])
