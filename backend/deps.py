"""Request-scoped helpers: the service, If-Match, and the bearer-token check."""

from __future__ import annotations

import hmac

from fastapi import Header, Request
from starlette.requests import HTTPConnection

from .errors import Forbidden, Unauthorized
from .service import Service, parse_if_match

WRITE_METHODS = ("POST", "PUT", "PATCH", "DELETE")


def service(request: Request) -> Service:
    return request.app.state.service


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
