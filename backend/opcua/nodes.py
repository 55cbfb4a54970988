"""The OPC UA variables: one table (string node id, type, meaning, REST equivalent) and the
functions that read their values from the service.

Every node id is ``ns=<index of urn:gantrycal>;s=<name>`` with the names below (docs/plc.md
lists them; a test checks that it lists every one). Lengths in mm, angles in degrees, matrices
row-major. The active calibration of a robot/camera pair is under
``Calibrations.<robot_id>.<camera_id>.`` with ``%`` and ``.`` in the ids written ``%25`` and
``%2E``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from calib_core.transforms import euler_from_rotation, nearest_rotation, quat_from_rotation

from .. import workflow as wf


@dataclass(frozen=True)
class VarSpec:
    """One variable: ``name`` is its string node id and its browse path (dots = levels)."""

    name: str
    vtype: str  # asyncua VariantType name: String, Double, Boolean, Int32, Int64, UInt32, DateTime
    doc: str
    rest: str
    length: int = 0  # a Double array of this fixed length (0: a scalar)


SERVICE_VARS: tuple[VarSpec, ...] = (
    VarSpec("Service.State", "String", "the active session's state (touching, capturing, "
            "ready_to_solve, solved, ready_to_verify, verified, verification_failed, accepted), "
            "or `idle` when there is no session", "GET /sessions/{id} → state"),
    VarSpec("Service.Busy", "Boolean", "true while a method call of this server, or an "
            "automatic capture on arrival, is running", "GET /sessions/{id}/next_move → status"),
    VarSpec("Service.ChangeCount", "UInt32", "counts the changes (any session, TCP, "
            "calibration, over REST or OPC UA); subscribe to it as the cue to read again",
            "GET /events (SSE) → seq"),
    VarSpec("Service.NextActionCode", "String", "what to do next, as a code (touch_corner, "
            "capture_station, solve, start_verification, verification_touch, "
            "verification_station, verify, accept, redo_verification, done, start_session)",
            "GET /sessions/{id} → next_action.code"),
    VarSpec("Service.NextActionMessage", "String", "what to do next, as one English sentence",
            "next_action.message"),
    VarSpec("Service.NextActionParams", "String", "JSON: the sentence's message_code and params "
            "(for a translated HMI text)", "next_action.message_code, params"),
    VarSpec("Service.LastErrorCode", "String", "code of the last refused method call or "
            "failed automatic capture (empty after a success)", "error body → code"),
    VarSpec("Service.LastErrorMessage", "String", "its sentence", "error body → message"),
    VarSpec("Service.AuthRequired", "Boolean", "methods need username/password (the token) "
            "over Basic256Sha256 SignAndEncrypt", "GET /health → auth_required"),
    VarSpec("Session.Id", "String", "the active session (the one most recently started or "
            "changed over either interface, or chosen with SelectSession)",
            "GET /sessions → id"),
    VarSpec("Session.State", "String", "its workflow state", "GET /sessions/{id} → state"),
    VarSpec("Session.Revision", "Int32", "its revision (increments on every change)",
            "GET /sessions/{id} → revision (ETag)"),
    VarSpec("Session.Phase", "String", "calibration, verification, closed (accepted) or empty",
            "derived from state"),
    VarSpec("Session.Step", "String", "the step the session waits for (= NextActionCode)",
            "next_action.code"),
    VarSpec("Session.Corner", "String", "the corner (A–D) to touch next, else empty",
            "next_action.params.corner"),
    VarSpec("Session.Station", "String", "the station to capture next (the plan's next one; "
            "V1, V2 ... in verification), else empty",
            "GET /sessions/{id}/next_move → station"),
    VarSpec("Session.StationsDone", "Int32", "calibration stations captured (fresh)",
            "GET /sessions/{id} → stations"),
    VarSpec("Session.StationsPlanned", "Int32", "stations in the session's plan (14 "
            "recommended, 3 paper)", "GET /sessions/{id}/next_move → total"),
    VarSpec("Session.VerificationStations", "Int32", "verification stations captured (fresh)",
            "GET /sessions/{id} → verification.stations"),
    VarSpec("Session.RobotId", "String", "its robot id", "setup.robot_id"),
    VarSpec("Session.CameraId", "String", "its camera id", "setup.camera_id"),
    VarSpec("Robot.Id", "String", "the robot whose TCP is shown (the active session's)",
            "—"),
    VarSpec("Robot.LastTcp", "Double", "its last TCP [x, y, z] (base mm); NaN when none",
            "GET /robot/tcp → tcp", 3),
    VarSpec("Robot.LastTcpTime", "DateTime", "when it was pushed (UTC)", "GET /robot/tcp → at"),
)

CALIBRATION_VARS: tuple[VarSpec, ...] = (
    VarSpec("Id", "Int64", "the calibration's id (0: none active)", "GET /calibrations/active "
            "→ id"),
    VarSpec("Name", "String", "its unique name (empty if none)", "→ name"),
    VarSpec("SessionId", "String", "the session it came from", "→ session_id"),
    VarSpec("AcceptedAt", "DateTime", "when it was accepted (UTC)", "→ accepted_at"),
    VarSpec("AcceptedBy", "String", "who accepted it", "→ accepted_by"),
    VarSpec("Method", "String", "solver (lsq, paper)", "→ method"),
    VarSpec("Cam2Tool", "Double", "cam2tool 4×4, row-major: X_tool = R·X_cam + T", "→ cam2tool",
            16),
    VarSpec("CameraToCommanded", "Double", "the 4×4 (row-major) that Transform and /transform "
            "apply: base = M·p + tcp; equals Cam2Tool unless solved with systematic-error "
            "corrections (then [A⁻¹R/s, A⁻¹T])", "→ result.camera_to_commanded", 16),
    VarSpec("R", "Double", "its rotation 3×3, row-major", "→ cam2tool[:3][:3]", 9),
    VarSpec("T", "Double", "its translation [x, y, z] mm", "→ cam2tool[:3][3]", 3),
    VarSpec("Quaternion", "Double", "its rotation as a unit quaternion [w, x, y, z], w ≥ 0",
            "→ result.quaternion_wxyz", 4),
    VarSpec("EulerZYXIntrinsic", "Double", "R = Rz(a)·Ry(b)·Rx(c): [a, b, c] deg (KUKA A, B, "
            "C)", "docs/conventions.md", 3),
    VarSpec("EulerXYZFixed", "Double", "about fixed X, Y, Z: [w, p, r] deg (FANUC W, P, R; ROS "
            "roll, pitch, yaw)", "docs/conventions.md", 3),
    VarSpec("EulerXYZIntrinsic", "Double", "R = Rx(a)·Ry(b)·Rz(c): [a, b, c] deg",
            "docs/conventions.md", 3),
    VarSpec("VerificationMeanMm", "Double", "verification mean error (mm)",
            "→ verification.mean_mm"),
    VarSpec("VerificationMaxMm", "Double", "verification worst point (mm)",
            "→ verification.max_mm"),
    VarSpec("ToleranceMm", "Double", "the tolerance it was verified against (mm)",
            "→ verification.tolerance_mm"),
    VarSpec("Passed", "Boolean", "the verification passed", "→ verification.passed"),
    VarSpec("Verdict", "String", "PASS or FAIL", "→ verification.passed"),
)

CALIBRATIONS_FOLDER = "Calibrations"
EULER = {"EulerZYXIntrinsic": "ZYX_intrinsic", "EulerXYZFixed": "XYZ_fixed",
         "EulerXYZIntrinsic": "XYZ_intrinsic"}
_VERIFICATION_STATES = {wf.State.SOLVED, wf.State.READY_TO_VERIFY, wf.State.VERIFIED,
                        wf.State.VERIFICATION_FAILED}


def id_segment(value: str) -> str:
    """A robot or camera id as one segment of a node id (``%`` → ``%25``, ``.`` → ``%2E``)."""
    return str(value).replace("%", "%25").replace(".", "%2E")


def pair_prefix(robot_id: str, camera_id: str) -> str:
    return f"{CALIBRATIONS_FOLDER}.{id_segment(robot_id)}.{id_segment(camera_id)}"


def phase_of(state: str | None) -> str:
    """``calibration`` / ``verification`` / ``closed`` for a session state ('' for none)."""
    if not state:
        return ""
    s = wf.State(state)
    if s is wf.State.ACCEPTED:
        return "closed"
    return "verification" if s in _VERIFICATION_STATES else "calibration"


def utc(ts: float | None) -> datetime | None:
    return None if ts is None else datetime.fromtimestamp(float(ts), UTC)


def _nan3() -> list[float]:
    return [math.nan] * 3


def service_values(view: dict | None, *, busy: bool, change_count: int, last_error: dict,
                   auth_required: bool, tcp: dict | None, robot_id: str,
                   station: str, stations_planned: int) -> dict[str, Any]:
    """Values of :data:`SERVICE_VARS` from the active session's view (``SessionView.view``)."""
    na = (view or {}).get("next_action") or {
        "code": "start_session", "message": "Start a session (StartSession or the wizard).",
        "message_code": "start_session", "params": {}}
    setup = (view or {}).get("setup") or {}
    params = na.get("params") or {}
    out = {
        "Service.State": view["state"] if view else "idle",
        "Service.Busy": bool(busy),
        "Service.ChangeCount": int(change_count) & 0xFFFFFFFF,
        "Service.NextActionCode": na["code"],
        "Service.NextActionMessage": na["message"],
        "Service.NextActionParams": json.dumps({"message_code": na.get("message_code"),
                                                "params": params}),
        "Service.LastErrorCode": last_error.get("code", ""),
        "Service.LastErrorMessage": last_error.get("message", ""),
        "Service.AuthRequired": bool(auth_required),
        "Session.Id": view["id"] if view else "",
        "Session.State": view["state"] if view else "",
        "Session.Revision": int(view["revision"]) if view else 0,
        "Session.Phase": phase_of(view["state"] if view else None),
        "Session.Step": na["code"] if view else "",
        "Session.Corner": str(params.get("corner") or ""),
        "Session.Station": station,
        "Session.StationsDone": sum(1 for s in (view or {}).get("stations", [])
                                    if not s["stale"]),
        "Session.StationsPlanned": int(stations_planned),
        "Session.VerificationStations": sum(
            1 for s in ((view or {}).get("verification") or {}).get("stations", [])
            if not s["stale"]),
        "Session.RobotId": setup.get("robot_id") or "",
        "Session.CameraId": setup.get("camera_id") or "",
        "Robot.Id": robot_id,
        "Robot.LastTcp": [float(v) for v in tcp["tcp"]] if tcp else _nan3(),
        "Robot.LastTcpTime": utc(tcp.get("at")) if tcp else None,
    }
    return out


def calibration_values(cal: dict | None) -> dict[str, Any]:
    """Values of :data:`CALIBRATION_VARS` (relative names) from a calibration record dict."""
    if cal is None:
        return {
            "Id": 0, "Name": "", "SessionId": "", "AcceptedAt": None, "AcceptedBy": "",
            "Method": "", "Cam2Tool": [math.nan] * 16, "CameraToCommanded": [math.nan] * 16,
            "R": [math.nan] * 9, "T": _nan3(),
            "Quaternion": [math.nan] * 4, **{k: _nan3() for k in EULER},
            "VerificationMeanMm": math.nan, "VerificationMaxMm": math.nan,
            "ToleranceMm": math.nan, "Passed": False, "Verdict": "",
        }
    m = np.asarray(cal["cam2tool"], float)
    R = m[:3, :3]
    Rn = nearest_rotation(R)  # as the solve result's quaternion and Euler angles
    v = cal.get("verification") or {}
    passed = v.get("passed")

    def num(x) -> float:
        return math.nan if x is None else float(x)

    return {
        "Id": int(cal["id"]), "Name": cal.get("name") or "",
        "SessionId": cal.get("session_id") or "", "AcceptedAt": utc(cal.get("accepted_at")),
        "AcceptedBy": cal.get("accepted_by") or "", "Method": cal.get("method") or "",
        "Cam2Tool": m.reshape(-1).tolist(),
        "CameraToCommanded": np.asarray((cal.get("result") or {}).get("camera_to_commanded", m),
                                        float).reshape(-1).tolist(),
        "R": R.reshape(-1).tolist(),
        "T": m[:3, 3].tolist(), "Quaternion": quat_from_rotation(Rn).tolist(),
        **{k: euler_from_rotation(Rn, conv).tolist() for k, conv in EULER.items()},
        "VerificationMeanMm": num(v.get("mean_mm")), "VerificationMaxMm": num(v.get("max_mm")),
        "ToleranceMm": num(v.get("tolerance_mm")), "Passed": bool(passed),
        "Verdict": "" if passed is None else ("PASS" if passed else "FAIL"),
    }
