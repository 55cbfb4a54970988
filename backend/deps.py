"""Request-scoped helpers: the service, If-Match, and the bearer-token check.

Routers that only read take a narrow dependency (one public method of the service, below)
instead of the whole service: they cannot reach the store or the service's internals.
"""

from __future__ import annotations

import hmac
from collections.abc import Callable

from fastapi import Header, Request
from starlette.requests import HTTPConnection

from calib_core.messages import sentence

from .errors import Forbidden, Unauthorized
from .service import Service, parse_if_match

WRITE_METHODS = ("POST", "PUT", "PATCH", "DELETE")


def service(request: Request) -> Service:
    return request.app.state.service


def stored_calibration(request: Request) -> Callable:
    """``(session_id, *, report=False) -> StoredCalibration``: a session's stored outcome."""
    return request.app.state.service.stored_calibration


def accepted_calibration(request: Request) -> Callable:
    """``(calibration_id) -> StoredCalibration``: an accepted calibration as accepted."""
    return request.app.state.service.accepted_calibration


def station_analysis(request: Request) -> Callable:
    """``(session_id, name, *, lift) -> (analysis | None, board, (w, h))`` via the analyzer."""
    return request.app.state.service.station_analysis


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
        raise Unauthorized(message_code="err_token_required",
                           hint_items=[sentence("hint_token_header")])
    scheme, _, value = auth.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(
        value.strip().encode(), token.encode()
    ):
        raise Forbidden(code="bad_token", message_code="err_bad_token",
                        hint_items=[sentence("hint_bad_token")])
