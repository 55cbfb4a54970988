"""The OPC UA methods: one table (arguments, outputs, REST equivalent) and their handlers.

Each handler calls the Service methods the REST routers call (with the same request models
for validation), so a session is one session whichever interface drives it. Every method
answers six outputs first — ``Status`` (an OPC UA StatusCode: Good, or the Bad code of the
REST status), ``HttpStatus``, ``Code``, ``Message``, ``Hint`` (the REST error body's code and
sentences; on success: ``ok`` and the next action's sentence), ``Detail`` (JSON: the whole
REST error body, or ``{"next_action", "warnings", "warning_items"}``) — then its own. The
call itself is Good whenever the method ran: a PLC reads ``Status`` (the outputs of a Bad call
may be dropped by a client).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from asyncua import ua

from calib_core.errors import InvalidInputError
from calib_core.jsonable import jsonable
from calib_core.messages import sentence
from calib_core.transforms import base_from_camera
from calib_core.verify import DEFAULT_TOLERANCE_MM

from ..errors import Conflict, PayloadTooLarge, describe, error_body
from ..models import AcceptIn, RobotTcpIn, SessionIn, TouchIn, TransformIn
from . import moves
from .nodes import phase_of

if TYPE_CHECKING:
    from .server import OpcUaServer

log = logging.getLogger("gantrycal.backend.opcua")


@dataclass(frozen=True)
class Arg:
    name: str
    vtype: str  # asyncua VariantType name
    doc: str
    array: bool = False


@dataclass(frozen=True)
class MethodSpec:
    name: str
    inputs: tuple[Arg, ...]
    outputs: tuple[Arg, ...]  # after COMMON_OUTPUTS
    doc: str
    rest: str
    handler: Callable[..., dict]


COMMON_OUTPUTS = (
    Arg("Status", "StatusCode", "Good, or BadInvalidArgument (422), BadInvalidState (409, "
        "412), BadNotFound (404), BadRequestTooLarge (413), BadUserAccessDenied (401/403), "
        "BadResourceUnavailable (503), BadInternalError (500)"),
    Arg("HttpStatus", "Int32", "the status the REST API answers for the same request"),
    Arg("Code", "String", "ok, or the REST error code (invalid_transition, invalid_input, "
        "invalid_request, grid_not_found, ...)"),
    Arg("Message", "String", "the REST error message; on success the next action's sentence"),
    Arg("Hint", "String", "what to do about the error (empty on success)"),
    Arg("Detail", "String", "JSON: the REST error body (message_code, params, state, "
        "allowed_events, ...), or next_action and warnings on success"),
)

STATUS_OF_HTTP = {
    400: ua.StatusCodes.BadInvalidArgument, 401: ua.StatusCodes.BadUserAccessDenied,
    403: ua.StatusCodes.BadUserAccessDenied, 404: ua.StatusCodes.BadNotFound,
    409: ua.StatusCodes.BadInvalidState, 412: ua.StatusCodes.BadInvalidState,
    413: ua.StatusCodes.BadRequestTooLarge, 422: ua.StatusCodes.BadInvalidArgument,
    503: ua.StatusCodes.BadResourceUnavailable,
}


class ArgumentError(InvalidInputError):
    """A method argument of the wrong type or count (REST: 422 invalid_request)."""

    code = "invalid_request"


# --------------------------------------------------------------------------- handlers


def _view_result(view: dict) -> dict:
    return {"_result": view}


def _session_view(ctx: OpcUaServer) -> tuple[str, dict]:
    sid = ctx.require_session()
    return sid, ctx.svc.sessions.get_session(sid)


def _phase(view: dict) -> str:
    p = phase_of(view["state"])
    return "verification" if p == "verification" else "calibration"


def push_tcp(ctx: OpcUaServer, robot_id: str, x: float, y: float, z: float) -> dict:
    body = RobotTcpIn.model_validate({"tcp": [x, y, z],
                                      "robot_id": robot_id or ctx.default_robot_id()})
    svc = ctx.svc
    entry = svc.robot.push(body.tcp, body.robot_id)  # as POST /robot/tcp (routers/robot.py)
    svc.events.publish("robot_tcp", None, **entry)
    svc.plc.on_tcp(body.robot_id, entry["tcp"])  # arrival at a planned station: capture it
    return {}


def start_session(ctx: OpcUaServer, robot_id: str, camera_id: str, operator: str,
                  tolerance_mm: float, plan: str) -> dict:
    body = {"robot_id": robot_id or None, "camera_id": camera_id or None,
            "operator": operator or None, "tolerance_mm": tolerance_mm or None,
            "plan": plan or None}
    model = SessionIn.model_validate({k: v for k, v in body.items() if v is not None})
    view = ctx.svc.sessions.create_session(model.model_dump(exclude_none=True))
    ctx.select(view["id"])
    return {"SessionId": view["id"], "_result": view}


def select_session(ctx: OpcUaServer, session_id: str) -> dict:
    view = ctx.svc.sessions.get_session(session_id)  # the REST 404 if unknown
    ctx.select(view["id"])
    return {"_result": view}


def record_touch(ctx: OpcUaServer, corner: str, from_robot: bool, base: list[float]) -> dict:
    sid, view = _session_view(ctx)
    body = TouchIn.model_validate({"base": list(base) or None, "from_robot": from_robot})
    return _view_result(ctx.svc.sessions.put_touch(sid, _phase(view), corner, body.model_dump(),
                                                   None))


def capture(ctx: OpcUaServer, station: str) -> dict:
    sid, view = _session_view(ctx)
    name = station or ctx.next_station(sid)
    if not name:
        raise Conflict(
            code="no_station_due",
            hint_items=[sentence("hint_opcua_follow_next")],
            message_code="err_opcua_no_station_due",
            params={"next": sentence(view["next_action"]["message_code"],
                                     view["next_action"]["message"],
                                     **view["next_action"]["params"])},
            state=view["state"])
    r = ctx.svc.sessions.put_station_capture(sid, _phase(view), name, {"capture": True}, None)
    return {"Station": name, "CirclesFound": int(r["station_result"]["circles_found"] or 0),
            "_result": r}


def next_move(ctx: OpcUaServer) -> dict:
    sid = ctx.require_session()
    m = moves.next_move(ctx.svc, sid)
    tcp = m.get("tcp")
    out = {"X": math.nan, "Y": math.nan, "Z": math.nan, "Station": m.get("station") or "",
           "Index": int(m.get("index") or 0), "Total": int(m.get("total") or 0),
           "Done": bool(m.get("done")), "HasTarget": tcp is not None and not m.get("done"),
           "AutoCapture": bool(m.get("auto_capture")) and tcp is not None,
           "_extra": {"next_move": {k: v for k, v in m.items() if k != "stations"}}}
    if out["HasTarget"]:
        out["X"], out["Y"], out["Z"] = (float(v) for v in tcp)
    return out


def solve(ctx: OpcUaServer) -> dict:
    sid = ctx.require_session()
    r = ctx.svc.calibration.solve(sid, {}, None)
    return {"Cam2Tool": np.asarray(r["result"]["cam2tool"], float).reshape(-1).tolist(),
            "_result": r}


def verify(ctx: OpcUaServer) -> dict:
    sid = ctx.require_session()
    r = ctx.svc.calibration.verify(sid, {}, None)
    v = r["verification"]["result"] or {}
    def num(x) -> float:
        return math.nan if x is None else float(x)

    return {"MeanMm": num(v.get("mean_mm")), "MaxMm": num(v.get("max_mm")),
            "Passed": bool(v.get("passed")), "_result": r}


def accept(ctx: OpcUaServer, operator: str) -> dict:
    sid = ctx.require_session()
    body = AcceptIn.model_validate({"accepted_by": operator or None})
    r = ctx.svc.calibration.accept(sid, body.model_dump(exclude_none=True), None)
    return {"CalibrationId": int(r["calibration"]["id"]), "_result": r}


def transform(ctx: OpcUaServer, points: list[float], tcp: list[float], robot_id: str,
              camera_id: str) -> dict:
    """As POST /transform (routers/transform.py): base = cam2tool · p + tcp."""
    svc = ctx.svc
    flat = list(points)
    if len(flat) % 3:
        raise InvalidInputError(message_code="err_opcua_points", params={"n": str(len(flat))},
                                hint_code="hint_opcua_points", field="points")
    n = len(flat) // 3
    limit = svc.settings.max_transform_points
    if n > limit:
        raise PayloadTooLarge(code="too_large", message_code="err_transform_too_many",
                              params={"n": str(n), "limit": str(limit)},
                              hint_items=[sentence("hint_transform_split")],
                              points=n, limit=limit)
    body = TransformIn.model_validate({
        "points": [flat[3 * i:3 * i + 3] for i in range(n)], "tcp": list(tcp) or None,
        "robot_id": robot_id or None, "camera_id": camera_id or None})
    cal_id, robot, camera, camera2tool = svc.registry.transform_calibration(
        body.robot_id, body.camera_id, None, None)
    if body.tcp is not None:
        p = np.asarray(body.tcp, float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise InvalidInputError(message_code="err_transform_tcp", field="tcp")
    else:
        p, _ = svc.robot.require(robot)
    pts = np.asarray(body.points, float).reshape(-1, 3)
    if not np.isfinite(pts).all():
        bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise InvalidInputError(message_code="err_transform_point", params={"index": str(bad)},
                                hint_code="hint_transform_drop_nan", field=f"points[{bad}]")
    base = base_from_camera(camera2tool, pts, p)  # the one place this map is written
    return {"Points": base.reshape(-1).tolist(), "CalibrationId": int(cal_id),
            "_extra": {"calibration_id": cal_id, "robot_id": robot, "camera_id": camera,
                       "tcp": p.tolist()}}


_D3 = "Double"
METHODS: tuple[MethodSpec, ...] = (
    MethodSpec("PushTcp", (Arg("RobotId", "String", "robot id ('' = the active session's)"),
                           Arg("X", _D3, "TCP x, base mm"), Arg("Y", _D3, "TCP y, base mm"),
                           Arg("Z", _D3, "TCP z, base mm")), (),
               "the gantry's current TCP; on the simulator it moves the simulated gantry; "
               "arriving at the planned station captures it", "POST /robot/tcp", push_tcp),
    MethodSpec("StartSession", (Arg("RobotId", "String", "'' = default"),
                                Arg("CameraId", "String", "'' = default"),
                                Arg("Operator", "String", "who calibrates (required "
                                    "unless the server runs with --no-require-operator)"),
                                Arg("ToleranceMm", _D3,
                                    f"verification tolerance, 0 = {DEFAULT_TOLERANCE_MM:g}"),
                                Arg("Plan", "String", "recommended, paper, '' = recommended")),
               (Arg("SessionId", "String", "the new session, now the active one"),),
               "start a calibration session", "POST /sessions", start_session),
    MethodSpec("SelectSession", (Arg("SessionId", "String", "an existing session"),), (),
               "make a session (e.g. one started in the wizard) the active one",
               "GET /sessions/{id}", select_session),
    MethodSpec("RecordTouch", (Arg("Corner", "String", "A, B, C or D"),
                               Arg("FromRobot", "Boolean", "take the last pushed TCP"),
                               Arg("Base", _D3, "[x, y, z] base mm when FromRobot is false; "
                                   "empty otherwise", array=True)), (),
               "record a corner touch (a verification touch after the solve)",
               "PUT /sessions/{id}/touches/{corner}, …/verification/touches/{corner}",
               record_touch),
    MethodSpec("Capture", (Arg("Station", "String", "station name; '' = Session.Station"),),
               (Arg("Station", "String", "the station captured"),
                Arg("CirclesFound", "Int32", "circles detected")),
               "capture a station with the server's camera at the current TCP (a "
               "verification station after the solve)",
               'PUT /sessions/{id}/stations/{name} {"capture": true}, …/verification/…',
               capture),
    MethodSpec("NextMove", (),
               (Arg("X", _D3, "target TCP x, base mm"), Arg("Y", _D3, "target y"),
                Arg("Z", _D3, "target z"), Arg("Station", "String", "the station there"),
                Arg("Index", "Int32", "its number in the plan, from 1"),
                Arg("Total", "Int32", "stations in the plan"),
                Arg("Done", "Boolean", "all planned stations are captured: Solve or Verify"),
                Arg("HasTarget", "Boolean", "X, Y, Z hold a target (false: position the "
                    "gantry by hand, e.g. P0 on a real rig)"),
                Arg("AutoCapture", "Boolean", "the server captures when the pushed TCP "
                    "arrives and settles (else call Capture)")),
               "where the gantry goes next", "GET /sessions/{id}/next_move", next_move),
    MethodSpec("Solve", (), (Arg("Cam2Tool", _D3, "the solved cam2tool 4×4, row-major",
                                 array=True),),
               "solve cam2tool from the touches and stations", "POST /sessions/{id}/solve",
               solve),
    MethodSpec("Verify", (), (Arg("MeanMm", _D3, "mean error, mm"),
                              Arg("MaxMm", _D3, "worst point, mm"),
                              Arg("Passed", "Boolean", "worst point within tolerance")),
               "check the solve against the verification touches",
               "POST /sessions/{id}/verify", verify),
    MethodSpec("Accept", (Arg("Operator", "String", "who accepts ('' = the session's "
                              "operator)"),),
               (Arg("CalibrationId", "Int64", "the now active calibration"),),
               "accept a verified calibration: it becomes the active one of its pair",
               "POST /sessions/{id}/accept", accept),
    MethodSpec("Transform", (Arg("Points", _D3, "camera points x0, y0, z0, x1, … mm",
                                 array=True),
                             Arg("Tcp", _D3, "[x, y, z] TCP at capture time; empty = the "
                                 "last pushed", array=True),
                             Arg("RobotId", "String", "'' = the only active pair"),
                             Arg("CameraId", "String", "'' = the only active pair")),
               (Arg("Points", _D3, "base points x0, y0, z0, … mm", array=True),
                Arg("CalibrationId", "Int64", "the calibration used")),
               "camera points → base frame with the active calibration", "POST /transform",
               transform),
)


# --------------------------------------------------------------------------- the call


def _vt(name: str) -> ua.VariantType:
    return getattr(ua.VariantType, name)


def argument(a: Arg) -> ua.Argument:
    """The OPC UA Argument description of one input or output."""
    arg = ua.Argument()
    arg.Name = a.name
    arg.DataType = ua.NodeId(_vt(a.vtype).value)
    arg.ValueRank = ua.ValueRank.OneDimension if a.array else ua.ValueRank.Scalar
    arg.ArrayDimensions = [0] if a.array else []
    arg.Description = ua.LocalizedText(a.doc)
    return arg


def _check_value(spec: MethodSpec, a: Arg, value: Any):
    def bad(vtype: str, array: bool = False):
        raise ArgumentError(
            message_code="err_opcua_argument_array" if array else "err_opcua_argument",
            params={"method": spec.name, "arg": a.name, "type": vtype, "value": repr(value)},
            hint_code="hint_opcua_method_docs", hint_params={"method": spec.name}, field=a.name)

    if a.array:
        if value is None:
            return []
        if not isinstance(value, list | tuple):
            bad("Double", array=True)
        return [_check_value(spec, Arg(a.name, a.vtype, a.doc), v) for v in value]
    if a.vtype == "String":
        if value is None:
            return ""
        if not isinstance(value, str):
            bad("String")
        return value
    if a.vtype == "Boolean":
        if not isinstance(value, bool):
            bad("Boolean")
        return value
    if a.vtype == "Double":
        if isinstance(value, bool) or not isinstance(value, int | float):
            bad("Double")
        return float(value)
    return value


def _check_args(spec: MethodSpec, values: list) -> list:
    if len(values) != len(spec.inputs):
        names = ", ".join(a.name for a in spec.inputs) or "none"
        raise ArgumentError(
            message_code="err_opcua_argument_count",
            params={"method": spec.name, "n": str(len(spec.inputs)), "names": names,
                    "got": str(len(values))},
            hint_code="hint_opcua_method_docs", hint_params={"method": spec.name},
            field="arguments")
    return [_check_value(spec, a, v) for a, v in zip(spec.inputs, values, strict=True)]


def _default(a: Arg):
    if a.array:
        return []
    return {"String": "", "Boolean": False, "Double": math.nan}.get(a.vtype, 0)


def _variant(a: Arg, value) -> ua.Variant:
    if a.vtype == "StatusCode":
        return ua.Variant(ua.StatusCode(value), ua.VariantType.StatusCode)
    return ua.Variant(value, _vt(a.vtype), is_array=a.array)


def _answer(spec: MethodSpec, status: int, http: int, body: dict, values: dict,
            detail: dict) -> list[ua.Variant]:
    common = [status, http, body.get("code", ""), body.get("message", ""),
              body.get("hint", ""), json.dumps(detail, default=str, allow_nan=False)
              if detail else ""]
    own = [values.get(a.name, _default(a)) for a in spec.outputs]
    return [_variant(a, v) for a, v in zip((*COMMON_OUTPUTS, *spec.outputs), [*common, *own],
                                           strict=True)]


def _success_detail(out: dict) -> dict:
    r = out.get("_result") or {}
    d = dict(out.get("_extra") or {})
    if r:
        d.update({"next_action": r.get("next_action"), "warnings": r.get("warnings", []),
                  "warning_items": r.get("warning_items", [])})
    return jsonable(d)


def make_callback(ctx: OpcUaServer, spec: MethodSpec):
    """The asyncua method callback of ``spec``: checks, runs the handler in a worker thread,
    and answers the common outputs (never raises: a refusal is an answer)."""

    async def callback(parent, *variants):
        values = [v.Value if isinstance(v, ua.Variant) else v for v in variants]
        ctx.busy_begin()
        try:
            args = _check_args(spec, values)
            out = await asyncio.to_thread(spec.handler, ctx, *args)
            ctx.set_last_error({})
        except Exception as exc:  # every refusal is an answer with the REST code
            described = describe(exc)
            if described is None:
                log.exception("OPC UA method %s failed", spec.name)
                described = 500, error_body(
                    "internal_error",
                    "the server hit an unexpected error; nothing from this request was saved",
                    "retry; if it happens again, send the server log to support")
            http, body = described
            ctx.set_last_error(body)
            status = STATUS_OF_HTTP.get(http, ua.StatusCodes.BadInternalError)
            return _answer(spec, status, http, body, {}, jsonable(body))
        finally:
            ctx.busy_end()
            with contextlib.suppress(Exception):  # the refresher retries
                await ctx.sync()
        detail = _success_detail(out)
        na = (out.get("_result") or {}).get("next_action") or ctx.next_action()
        body = {"code": "ok", "message": (na or {}).get("message", ""), "hint": ""}
        return _answer(spec, ua.StatusCodes.Good, 200, body, out, detail)

    return callback
