"""Where the gantry goes next, for NextMove and ``Session.Station`` (base frame, mm).

Calibration: the session's plan from the PLC-driven planner (``Service.next_move``, the REST
``GET /sessions/{id}/next_move``; a pushed TCP that arrives and settles is captured by the
server). Verification: V1–V4 around the TCP that puts the moved board where P0 saw it
(:func:`calib_core.plan.verification_plan`), captured by the PLC's ``Capture`` call.
"""

from __future__ import annotations

import numpy as np

from calib_core.errors import CalibError
from calib_core.messages import sentence
from calib_core.plan import (
    VERIFICATION_OFFSETS,
    StationPlan,
    paper_plan,
    recommended_plan,
    verification_plan,
)

from .. import workflow as wf
from ..errors import ApiError, Conflict
from ..plc_plan import plan_kind, station_plan
from ..service import Service
from ..store import SessionRec
from .nodes import phase_of


def _fresh(d: dict) -> dict:
    return {k: v for k, v in d.items() if not v.stale}


def calibration_plan(rec: SessionRec) -> StationPlan | None:
    """The session's calibration plan (backend/plc_plan.py), None before P0 or without room.

    Pure: reads the stored detection of P0, arms nothing."""
    try:
        return station_plan(rec, plan_kind(rec))
    except (ApiError, CalibError):
        return None


def verification_move(svc: Service, rec: SessionRec) -> dict:
    """The next verification station: ``{"station", "tcp", "index", "total", ...}`` or done."""
    cal = _fresh(rec.touches)
    ver = _fresh(rec.verification_touches)
    corners = [c for c in wf.CORNERS if c in cal and c in ver]
    p0 = _fresh(rec.stations).get("P0")
    if len(corners) < len(wf.CORNERS) or p0 is None:
        missing = [c for c in wf.CORNERS if c not in ver]
        raise Conflict(
            "the verification stations are placed from the verification touches: touch "
            f"{', '.join(missing)} first", code="verification_touch_first",
            hint="touch the verification corners A–D after the board was moved",
            message_code="err_opcua_verification_touch_first",
            params={"missing": ", ".join(missing)},
            hint_items=[sentence("hint_opcua_touch_verification", "touch the verification "
                                 "corners A–D after the board was moved")],
            state=rec.state)
    cal_plan = calibration_plan(rec)
    plan = verification_plan(p0.tcp, [cal[c].base for c in corners],
                             [ver[c].base for c in corners],
                             step_mm=cal_plan.step_mm if cal_plan is not None else None)
    done = len(_fresh(rec.verification_stations))
    common = {"plan": "verification", "auto_capture": False, "total": len(plan.names),
              "captured": done, "step_mm": plan.step_mm}
    taken = set(_fresh(rec.verification_stations))
    todo = [(i, n, t) for i, (n, t) in enumerate(zip(plan.names, plan.tcps, strict=True))
            if n not in taken]
    if not todo or done >= len(plan.names):
        return {**common, "done": True}
    i, name, tcp = todo[0]
    return {**common, "station": name, "tcp": np.asarray(tcp).tolist(), "index": i + 1}


def next_move(svc: Service, session_id: str) -> dict:
    """The next move of the session, calibration or verification (see the module doc)."""
    rec = svc.store.load_session(session_id)
    if rec is None:
        svc.sessions.get_session(session_id)  # raises the REST 404
    phase = phase_of(rec.state)
    if phase == "verification":
        return verification_move(svc, rec)
    return svc.plc.next_move(session_id)


def next_station(svc: Service, rec: SessionRec) -> tuple[str, int]:
    """(the station to capture next or '', stations planned), arming nothing."""
    phase = phase_of(rec.state)
    if phase == "verification":
        try:
            m = verification_move(svc, rec)
        except (CalibError, ApiError):  # verification touches missing: next is a touch
            return "", len(VERIFICATION_OFFSETS)
        return m.get("station", ""), m["total"]
    if phase != "calibration" or rec.state == wf.State.TOUCHING.value:
        return "", 0
    plan = calibration_plan(rec)
    if plan is None:
        names = (paper_plan if plan_kind(rec) == "paper" else recommended_plan)(np.zeros(3)).names
        return ("P0" if "P0" not in _fresh(rec.stations) else ""), len(names)
    fresh = _fresh(rec.stations)
    return next((n for n in plan.names if n not in fresh), ""), len(plan.names)
