"""Request-scoped helpers: the service's parts, If-Match, and the bearer-token check.

Routers take a narrow dependency (the part of the service they need, or one public method of
it, below) instead of the whole service: they cannot reach the store or the parts' internals.
"""

from __future__ import annotations

import hmac
from collections.abc import Callable

from fastapi import Header, Request
from starlette.requests import HTTPConnection

from calib_core.messages import sentence

from .bundles import Bundles
from .calibration import Calibration
from .config import Settings
from .errors import Forbidden, Unauthorized, Unprocessable
from .events import EventBroker
from .failed_captures import FailedCaptures
from .plc_plan import PlcPlanner
from .registry import Registry
from .service import Service
from .session_data import SessionData
from .sim_rig import SimulatedRig
from .sources import CameraSource, RobotTcp

WRITE_METHODS = ("POST", "PUT", "PATCH", "DELETE")


def service(request: Request) -> Service:
    """The whole service (its parts wired together): for the app and OPC UA, not routers."""
    return request.app.state.service


def session_data(request: Request) -> SessionData:
    """Sessions, touches, stations, fixes."""
    return request.app.state.service.sessions


def calibration(request: Request) -> Calibration:
    """Solve, verify, accept."""
    return request.app.state.service.calibration


def registry(request: Request) -> Registry:
    """Accepted calibrations, activation, audit, the /transform map."""
    return request.app.state.service.registry


def bundles(request: Request) -> Bundles:
    """Bundle download and upload."""
    return request.app.state.service.bundles


def events(request: Request) -> EventBroker:
    """The event broker (SSE subscriptions, sim/robot events)."""
    return request.app.state.service.events


def robot_tcp(request: Request) -> RobotTcp:
    """The robot TCP gateway (pushed and latest TCPs)."""
    return request.app.state.service.robot


def camera(request: Request) -> CameraSource:
    """The camera source."""
    return request.app.state.service.camera


def sim_rig(request: Request) -> SimulatedRig | None:
    """The simulated rig (None unless --source sim)."""
    return request.app.state.service.sim


def plc(request: Request) -> PlcPlanner:
    """The PLC planner (next move, capture on arrival)."""
    return request.app.state.service.plc


def failed_captures(request: Request) -> FailedCaptures:
    """The images of refused captures (in memory)."""
    return request.app.state.service.failed_captures


def settings(request: Request) -> Settings:
    """The server's settings."""
    return request.app.state.settings


def store_description(request: Request) -> dict:
    """What the store is and whether it is reachable (``Store.describe()``), for /health."""
    return request.app.state.store.describe()


def stored_calibration(request: Request) -> Callable:
    """``(session_id, *, report=False) -> StoredCalibration``: a session's stored outcome."""
    return request.app.state.service.calibration.stored_calibration


def accepted_calibration(request: Request) -> Callable:
    """``(calibration_id) -> StoredCalibration``: an accepted calibration as accepted."""
    return request.app.state.service.registry.accepted_calibration


def station_analysis(request: Request) -> Callable:
    """``(session_id, name, *, lift) -> (analysis | None, board, (w, h))`` via the analyzer."""
    return request.app.state.service.analyzer.station_analysis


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


def if_match(if_match: str | None = Header(None, alias="If-Match")) -> int | None:
    return parse_if_match(if_match)


def require_token(conn: HTTPConnection) -> None:
    """Every write (and /transform, a POST) needs ``Authorization: Bearer <token>``.

    Takes an ``HTTPConnection`` so it also applies (as a no-op: no method) to websockets."""
    token = conn.app.state.settings.token
    if not token or conn.scope.get("method") not in WRITE_METHODS:
        return
    auth = conn.headers.get("authorization")
    if not auth:
        raise Unauthorized(
            "this server requires a token for writes and /transform",
            hint="send the header 'Authorization: Bearer <token>' (the --token of the server)",
        )
    scheme, _, value = auth.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(
        value.strip().encode(), token.encode()
    ):
        raise Forbidden("the token is wrong", code="bad_token",
                        hint="use the --token the server was started with")
