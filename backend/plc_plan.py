"""The PLC-driven station plan: where the gantry goes next, and capture on arrival.

A PLC (or a kiosk script, or the wizard) asks ``GET /sessions/{id}/next_move`` and gets the next
station of the session's plan (``setup.plan``: ``recommended``, 14 stations, or ``paper``, the
paper's P0/PX/PY) with its commanded TCP (base frame, mm). Asking arms the session: when the
gantry then reports arrival (``POST /robot/tcp`` within :attr:`ARRIVAL_TOLERANCE_MM` of the target
and still there :attr:`SETTLE_S` later, no push outside the tolerance in between) the station is
captured by itself with the server's camera source, as ``PUT .../stations/{name}
{"capture": true}`` would. A failed capture (grid not found, …) is kept as ``last_error`` of the
next answer and published as a ``plc`` event; pushing the TCP again retries.

P0's TCP cannot be planned before P0 exists (the step comes from P0's image): on the simulator it
is the TCP that centres the board in view; elsewhere ``tcp`` is ``null`` and the operator
positions the gantry and captures P0 (the moves after it are then planned from it).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from calib_core.messages import sentence
from calib_core.plan import PLANS, StationPlan, max_step_mm, paper_plan, recommended_plan

from . import workflow as wf
from .errors import Conflict, NotFound, Unprocessable, describe

log = logging.getLogger("gantrycal.backend.plc")

#: arrival: the pushed TCP is within this distance (mm, Euclidean) of the target ...
ARRIVAL_TOLERANCE_MM = 0.5
#: ... and still (no push outside the tolerance) this long after the first push within it
SETTLE_S = 0.5
#: the smallest step that still determines the rotation (calib_core.plan / routers/plan.py)
MIN_STEP_MM = 10.0

#: what each station adds, as a sentence code (frontend/i18n: "plan.<code>")
ADDS = {
    "P0": "adds_p0", "PX": "adds_px", "PY": "adds_py",
    "PXn": "adds_opposite", "PYn": "adds_opposite",
    "PXY": "adds_diagonal", "PXnY": "adds_diagonal", "PXYn": "adds_diagonal",
    "PXnYn": "adds_diagonal",
    "PZ": "adds_z", "PZXY": "adds_z_diagonal", "PZXnY": "adds_z_diagonal",
    "PZXYn": "adds_z_diagonal", "PZXnYn": "adds_z_diagonal",
}
ADDS_TEXT = {
    "adds_p0": "the reference pose: every move is measured from here",
    "adds_px": "a move along base X: the first rotation axis",
    "adds_py": "a move along base Y: the second rotation axis",
    "adds_opposite": "the opposite move: cancels a one-sided error of the first",
    "adds_diagonal": "a diagonal move: more spread in XY, less rotation noise",
    "adds_z": "a level farther from the board: sees a scale and Z error",
    "adds_z_diagonal": "spread at the far level: rotation about X and Y from Z",
}


@dataclass
class _Target:
    station: str
    tcp: np.ndarray
    robot_id: str
    arrived_at: float | None = None  # time.monotonic() of the first push within tolerance
    arrived_wall: float = 0.0  # time.time() of the same push (folder files' mtime clock)
    timer: threading.Timer | None = None
    capturing: bool = False


def plan_kind(rec) -> str:
    return rec.setup.get("plan") or PLANS[0]


def station_plan(rec, kind: str) -> StationPlan:
    """The session's plan from its stored P0 (its detected and lifted centres, no re-analysis).

    Raises a 422 naming what is missing when P0 cannot carry a plan."""
    p0 = rec.stations.get("P0")
    if p0 is None or p0.stale:
        raise Conflict(code="plan_needs_p0", message_code="err_plan_needs_p0",
                       hint_items=[sentence("hint_whole_board")])
    det = p0.summary.get("detection") or {}
    centres_px = det.get("centres_px")
    centres_cam = p0.summary.get("centres_cam")
    if not centres_px or not centres_cam:
        raise Unprocessable(code="plan_needs_p0", message_code="err_plan_p0_no_grid",
                            hint_items=[sentence("hint_plan_capture_p0")])
    cam = np.array([[np.nan if v is None else v for v in p] for p in centres_cam], float)
    step = max_step_mm(np.asarray(centres_px, float), cam, (p0.width, p0.height),
                       diameter_mm=float(rec.setup["board"]["diameter_mm"]))
    if step < MIN_STEP_MM:
        raise Unprocessable(
            code="plan_no_room", message_code="err_plan_no_room", params={"mm": f"{step:.0f}"},
            hint_items=[sentence("hint_plan_no_room")], step_mm=step)
    make = recommended_plan if kind == "recommended" else paper_plan
    return make(np.asarray(p0.tcp, float), step_mm=step)


class PlcPlanner:
    """Arms sessions for capture on arrival; owned by the Service (one per app)."""

    def __init__(self, svc, *, tolerance_mm: float = ARRIVAL_TOLERANCE_MM,
                 settle_s: float = SETTLE_S) -> None:
        self.svc = svc
        self.tolerance_mm = float(tolerance_mm)
        self.settle_s = float(settle_s)
        self._lock = threading.Lock()
        self._armed: dict[str, _Target] = {}
        self._errors: dict[str, dict] = {}

    # --------------------------------------------------------------- the answer
    def next_move(self, session_id: str, *, arm: bool = True) -> dict:
        """The next station (see the module docstring); ``arm=False`` only looks (a display
        that must not make a pushed TCP capture anything)."""
        rec = self.svc.store.load_session(session_id)
        if rec is None:
            from .records import no_session

            raise NotFound(code="session_not_found",
                           session_id=session_id, **no_session(session_id))
        state = wf.State(rec.state)
        kind = plan_kind(rec)
        if state is wf.State.TOUCHING:
            raise Conflict(
                code="plan_touch_first", message_code="err_plan_touch_first",
                hint_items=[sentence("refusal_touch_first")], state=rec.state)
        if state is wf.State.ACCEPTED:
            self._disarm(session_id)
            return {"done": True, "plan": kind, "reason": "accepted"}
        fresh = {n for n, s in rec.stations.items() if not s.stale}
        common = {"plan": kind, "tolerance_mm": self.tolerance_mm, "settle_s": self.settle_s,
                  "auto_capture": self.svc.camera.kind != "upload",
                  "robot_id": rec.setup.get("robot_id") or "default"}
        if "P0" not in fresh:
            names = (recommended_plan if kind == "recommended" else paper_plan)(np.zeros(3)).names
            tcp = self.svc.sim.rig.tcp_centred() if self.svc.sim is not None else None
            out = {**common, "station": "P0", "tcp": None if tcp is None else tcp.tolist(),
                   "index": 1, "total": len(names), "captured": 0, "adds": ADDS["P0"],
                   "stations": [{"name": n, "tcp": None, "adds": ADDS.get(n),
                                 "captured": False} for n in names]}
            if tcp is None:
                out["hint"] = ("position the gantry with the whole board in view and capture P0;"
                               " the moves after it are planned from it")
                out["hint_code"] = "plc_p0_manual"
        else:
            plan = station_plan(rec, kind)
            todo = [(i, n, t) for i, (n, t) in enumerate(zip(plan.names, plan.tcps, strict=True))
                    if n not in fresh]
            captured = len(plan.names) - len(todo)
            common["stations"] = [{"name": n, "tcp": t.tolist(), "adds": ADDS.get(n),
                                   "captured": n in fresh}
                                  for n, t in zip(plan.names, plan.tcps, strict=True)]
            if not todo:
                self._disarm(session_id)
                return {**common, "done": True, "total": len(plan.names), "captured": captured,
                        "step_mm": plan.step_mm}
            i, name, tcp = todo[0]
            out = {**common, "station": name, "tcp": tcp.tolist(), "index": i + 1,
                   "total": len(plan.names), "captured": captured, "adds": ADDS.get(name),
                   "step_mm": plan.step_mm}
        with self._lock:
            err = self._errors.get(session_id)
            if err is not None and err.get("station") != out["station"]:
                self._errors.pop(session_id, None)
                err = None
            if not arm:  # a look that also disarms: after a solve no push captures by itself
                t = self._armed.get(session_id)
                if t is None or not t.capturing:
                    self._disarm_locked(session_id)
                out["status"] = "capturing" if t is not None and t.capturing else "not_armed"
            elif out["tcp"] is not None:
                old = self._armed.get(session_id)
                same = old is not None and old.station == out["station"] and np.allclose(
                    old.tcp, out["tcp"])
                if not same:
                    if old is not None and old.timer is not None:
                        old.timer.cancel()
                    self._armed[session_id] = _Target(out["station"], np.array(out["tcp"]),
                                                      common["robot_id"])
                t = self._armed[session_id]
                out["status"] = ("capturing" if t.capturing else "settling"
                                 if t.arrived_at is not None else "moving")
            else:
                self._disarm_locked(session_id)
                out["status"] = "operator"
        out["last_error"] = err
        return out

    # --------------------------------------------------------------- arrival
    def on_tcp(self, robot_id: str, tcp) -> None:
        """Hook of ``POST /robot/tcp``: start (or cancel) the settle timer of armed sessions."""
        p = np.asarray(tcp, float)
        now = time.monotonic()
        with self._lock:
            for sid, t in self._armed.items():
                if t.robot_id != robot_id or t.capturing:
                    continue
                if float(np.linalg.norm(p - t.tcp)) <= self.tolerance_mm:
                    if t.arrived_at is None:
                        t.arrived_at, t.arrived_wall = now, time.time()
                        t.timer = threading.Timer(self.settle_s, self._settled, (sid, t))
                        t.timer.daemon = True
                        t.timer.start()
                elif t.arrived_at is not None:  # moved away again: not settled
                    if t.timer is not None:
                        t.timer.cancel()
                    t.arrived_at, t.timer = None, None

    def _settled(self, sid: str, t: _Target) -> None:
        with self._lock:
            if self._armed.get(sid) is not t or t.arrived_at is None:
                return
            t.capturing = True
        self.svc.events.publish("plc", sid, what="capturing", station=t.station,
                                tcp=t.tcp.tolist())
        try:
            body = {"capture": True}
            if self.svc.camera.kind == "folder":
                body["file"] = self._new_pair_since(t.arrived_wall)
            self.svc.sessions.put_station_capture(sid, "calibration", t.station, body, None)
        except Exception as e:  # reported to the PLC (next_move) and the wizard (event)
            described = describe(e)  # the REST answer's body (e.g. 503 store_unavailable)
            known = described is not None
            body = described[1] if known else {
                "code": "capture_failed", "message": "the capture failed (see the server log)"}
            if not known:
                log.exception("PLC capture of %s in session %s failed", t.station, sid)
            with self._lock:
                self._errors[sid] = {**body, "station": t.station}
                t.capturing, t.arrived_at, t.timer = False, None, None
            self.svc.events.publish("plc", sid, what="capture_failed", station=t.station,
                                    error=body)
            return
        with self._lock:
            self._errors.pop(sid, None)
            if self._armed.get(sid) is t:
                del self._armed[sid]
        self.svc.events.publish("plc", sid, what="captured", station=t.station)
        try:  # arm the next station at once: a PLC may push before it asks
            self.next_move(sid)
        except Exception:  # the next answer will say why (P0 manual, plan not possible, ...)
            pass

    def _new_pair_since(self, wall_time: float) -> str:
        """Folder source: the stem of the newest pair written after the arrival (never an older
        capture taken for the previous station)."""
        pairs = [p for p in self.svc.camera.pairs() if p["mtime"] >= wall_time]
        if not pairs:
            raise Conflict(
                code="capture_not_ready", message_code="err_plc_no_new_pair",
                params={"folder": str(self.svc.camera.folder)},
                hint_items=[sentence("hint_plc_trigger_on_arrival")])
        return pairs[0]["stem"]

    def _disarm(self, sid: str) -> None:
        with self._lock:
            self._disarm_locked(sid)

    def _disarm_locked(self, sid: str) -> None:
        t = self._armed.pop(sid, None)
        if t is not None and t.timer is not None:
            t.timer.cancel()

    def close(self) -> None:
        with self._lock:
            for sid in list(self._armed):
                self._disarm_locked(sid)
