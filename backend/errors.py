"""The one place that maps errors to HTTP responses. Routers raise; they never catch.

Every error body has one shape: ``{"code", "message", "hint", ...fields}``.

- core ``InvalidInputError`` / ``DegenerateDataError`` (bad or degenerate data) → 422
- core ``TooLargeError`` and :class:`PayloadTooLarge` → 413
- core ``PdfRendererMissingError`` (no Chromium on the server) → 503 ``pdf_renderer_missing``;
  ``PdfRenderError`` (Chromium failed) → a logged 500 ``pdf_render_failed``: the server's
  fault, not the request's, but each with its own message and hint (the HTML report still works)
- :class:`~backend.workflow.InvalidTransition` and :class:`Conflict` (wrong state) → 409,
  with the current ``state`` and ``next_action``
- :class:`NotFound` → 404; :class:`StaleRevision` → 412; :class:`Unauthorized` → 401;
  :class:`Forbidden` → 403
- :class:`~backend.store.StoreUnavailable` (database unreachable, connection lost mid-write:
  rolled back) → 503 ``store_unavailable`` with the reason and ``Retry-After``;
  :class:`~backend.store.BlobMissing` (a session whose captures are on another cell) → 409
  ``capture_not_on_this_cell``
- request validation (FastAPI/pydantic) → 422 ``invalid_request`` with each bad field
- a full data folder (ENOSPC) → 507 ``storage_full``; a read-only one (EROFS) → 503
  ``storage_read_only``; nothing of the request is saved (the store writes atomically)
- anything else → a logged 500 with a generic message (never the exception text)
"""

from __future__ import annotations

import errno
import logging
import sqlite3
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from calib_core.errors import CalibError, TooLargeError
from calib_core.messages import english, sentence
from calib_core.report import PdfRendererMissingError, PdfRenderError

from .store import BlobMissing, StoreUnavailable
from .workflow import InvalidTransition

log = logging.getLogger("gantrycal.backend")


class ApiError(Exception):
    """An expected refusal with an HTTP status, a code and fields."""

    status = 400
    code = "bad_request"

    def __init__(self, message: str | None = None, *, hint: str = "", code: str | None = None,
                 message_code: str | None = None, params: dict | None = None,
                 hint_items: list[dict] | None = None, **fields: Any):
        # message and hint are rendered from the sentence catalog (calib_core/catalog/)
        if message_code:
            message = english(message_code, params, message)
        if hint_items and not hint:
            hint = "; ".join(i.get("message", "") for i in hint_items if i.get("message"))
        message = message or ""
        super().__init__(message)
        self.message = message
        self.hint = hint
        if code:
            self.code = code
        self.fields = fields
        # for translated UIs (calib_core/messages.py): the message as a sentence code + params,
        # the hint as sentences; message/hint stay the English text
        self.i18n: dict[str, Any] = {}
        if message_code:
            self.i18n = {"message_code": message_code, "params": params or {}}
        if hint_items:
            self.i18n["hint_items"] = hint_items

    def to_dict(self) -> dict[str, Any]:
        return {"code": self.code, "message": self.message, "hint": self.hint, **self.i18n,
                **self.fields}


class NotFound(ApiError):
    status = 404
    code = "not_found"


class Conflict(ApiError):
    """The request is fine but the session (or server) is not in a state to do it."""

    status = 409
    code = "conflict"


class StaleRevision(ApiError):
    status = 412
    code = "stale_revision"


class PayloadTooLarge(ApiError):
    status = 413
    code = "too_large"


class StorageLow(ApiError):
    """Too little free space in the data folder for an upload's body (refused before it is
    read); a full disk met while writing is the OSError handler's 507 ``storage_full``."""

    status = 507
    code = "storage_full"


class Unprocessable(ApiError):
    """Well-formed request whose data cannot be used (grid not found, move too short...)."""

    status = 422
    code = "unprocessable"


class Unauthorized(ApiError):
    status = 401
    code = "unauthorized"


class Forbidden(ApiError):
    status = 403
    code = "forbidden"


def _json(status: int, body: dict, headers: dict | None = None) -> JSONResponse:
    return JSONResponse(body, status_code=status, headers=headers)


def error_body(code: str, message: str | None = None, hint: str = "", **fields: Any
               ) -> dict[str, Any]:
    """The one error shape; with ``message_code`` (+ ``params``, ``hint_items``) the English
    message and hint are rendered from the sentence catalog."""
    if fields.get("message_code"):
        message = english(fields["message_code"], fields.get("params"), message)
    if fields.get("hint_items") and not hint:
        hint = "; ".join(i["message"] for i in fields["hint_items"] if i.get("message"))
    return {"code": code, "message": message or "", "hint": hint, **fields}


def _field_path(loc) -> str:
    parts = [str(p) for p in loc if p not in ("body", "query", "path", "header")]
    return ".".join(parts) or ".".join(str(p) for p in loc)


def install(app: FastAPI) -> None:
    """Register the handlers on ``app``."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        headers = ({"WWW-Authenticate": "Bearer"} if exc.status == 401
                   else {"Retry-After": "2"} if exc.status == 503 else None)
        return _json(exc.status, exc.to_dict(), headers)

    @app.exception_handler(StoreUnavailable)
    async def _store_unavailable(request: Request, exc: StoreUnavailable):
        log.warning("store unavailable on %s %s: %s", request.method, request.url.path,
                    exc.reason)
        return _json(503, store_unavailable_body(exc), {"Retry-After": str(exc.retry_after_s)})

    @app.exception_handler(BlobMissing)
    async def _blob_missing(request: Request, exc: BlobMissing):
        return _json(409, error_body(
            "capture_not_on_this_cell", blob=exc.name, cell_id=exc.cell_id,
            message_code="err_capture_not_on_this_cell",
            params={"blob": exc.name, "cell": str(exc.cell_id or "-")},
            hint_items=[sentence("hint_open_on_its_cell")]))

    @app.exception_handler(InvalidTransition)
    async def _transition(request: Request, exc: InvalidTransition):
        body = exc.to_dict()
        extra = getattr(exc, "session_fields", None)
        if extra:
            body.update(extra)
        return _json(409, body)

    @app.exception_handler(PdfRendererMissingError)
    async def _pdf_missing(request: Request, exc: PdfRendererMissingError):
        log.warning("PDF report asked for on %s but %s", request.url.path, exc.message)
        return _json(503, error_body(exc.code, message_code="err_pdf_renderer_missing",
                                     params={},
                                     hint_items=[sentence("hint_pdf_renderer_missing",
                                                          command="apt-get install chromium")]))

    @app.exception_handler(PdfRenderError)
    async def _pdf_failed(request: Request, exc: PdfRenderError):
        # Chromium's stderr (in the hint) names server paths: the log gets it, the client not
        log.error("PDF report on %s failed: %s (%s)", request.url.path, exc.message, exc.hint)
        return _json(500, error_body(exc.code, message_code="err_pdf_render_failed",
                                     params={"detail": exc.message},
                                     hint_items=[sentence("hint_pdf_render_failed")]))

    @app.exception_handler(CalibError)
    async def _calib(request: Request, exc: CalibError):
        status = 413 if isinstance(exc, TooLargeError) else 422
        return _json(status, _scrubbed(_jsonable(exc.to_dict()), request))

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        errors = [
            {"field": _field_path(e.get("loc", ())), "message": e.get("msg", "invalid")}
            for e in exc.errors()
        ]
        first = errors[0] if errors else {"field": "", "message": "invalid request"}
        return _json(
            422,
            error_body(
                "invalid_request",
                f"{first['field']}: {first['message']}" if first["field"] else first["message"],
                "see docs/api.md or /docs for the expected body",
                errors=errors,
            ),
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        codes = {404: "not_found", 405: "method_not_allowed", 413: "too_large"}
        if exc.status_code == 400:  # the framework's malformed body / multipart: bad data
            message = exc.detail if isinstance(exc.detail, str) else "malformed request body"
            return _json(422, error_body("invalid_request", message,
                                         "see docs/api.md or /docs for the expected body"))
        code = codes.get(exc.status_code, "http_error")
        hint = "see /docs for the endpoints" if exc.status_code in (404, 405) else ""
        message = exc.detail if isinstance(exc.detail, str) else "request refused"
        if exc.status_code == 404 and message == "Not Found":
            message = f"no endpoint {request.method} {request.url.path}"
        headers = getattr(exc, "headers", None)
        return _json(exc.status_code, error_body(code, message, hint), headers)

    @app.exception_handler(OSError)
    async def _storage(request: Request, exc: OSError):
        """A full or read-only data folder: the server's state, said plainly (not a 500)."""
        return await _storage_error(request, exc.errno, exc)

    @app.exception_handler(sqlite3.OperationalError)
    async def _sqlite(request: Request, exc: sqlite3.OperationalError):
        # SQLite's result code when the driver gives it; its text only for errors raised
        # without one
        sq = getattr(exc, "sqlite_errorcode", None)
        if sq is not None:
            code = {sqlite3.SQLITE_FULL: errno.ENOSPC,
                    sqlite3.SQLITE_READONLY: errno.EROFS}.get(sq & 0xFF)
        else:
            text = str(exc).lower()
            code = (errno.ENOSPC if "full" in text else errno.EROFS if "readonly" in text
                    or "read-only" in text else None)
        return await _storage_error(request, code, exc)

    async def _storage_error(request: Request, code, exc: Exception):
        if code in (errno.ENOSPC, errno.EDQUOT):
            log.error("data folder full on %s %s: %s", request.method, request.url.path, exc)
            return _json(507, error_body("storage_full", message_code="err_storage_full",
                                         params={}, hint_items=[sentence("hint_storage_full")]))
        if code == errno.EROFS:
            log.error("data folder read-only on %s %s: %s", request.method, request.url.path,
                      exc)
            return _json(503, error_body("storage_read_only", message_code="err_storage_read_only",
                                         params={},
                                         hint_items=[sentence("hint_storage_read_only")]))
        return await _unexpected(request, exc)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        return _json(
            500,
            error_body("internal_error", message_code="err_internal", params={},
                       hint_items=[sentence("hint_internal")]),
        )


def _scrubbed(body: dict, request: Request) -> dict:
    """The last guard on 4xx bodies: no library reprs, no paths of the server's own files
    (its data folder, the installed libraries) in any string of the body."""
    from calib_core.formats._io import scrub_reprs

    settings = getattr(request.app.state, "settings", None)
    data_dir = str(settings.data_dir.resolve()) if settings is not None else None

    def conv(v):
        if isinstance(v, str):
            v = scrub_reprs(v)
            return v.replace(data_dir, "(data folder)") if data_dir else v
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, list):
            return [conv(x) for x in v]
        return v

    return conv(body)


def _jsonable(d: dict) -> dict:
    """Core error fields may hold numpy values (or NaN): make them strict JSON."""
    from calib_core.jsonable import jsonable

    return jsonable(d)


def store_unavailable_body(exc: StoreUnavailable) -> dict[str, Any]:
    """The 503 ``store_unavailable`` body (REST and the OPC UA methods answer the same)."""
    where = exc.where or "the database"
    code, hint_code = (
        ("err_store_outcome_unknown", "hint_store_reload_check") if exc.outcome_unknown
        else ("err_store_unavailable", "hint_store_retry"))
    return error_body("store_unavailable", reason=exc.reason, store=where,
                      outcome_unknown=exc.outcome_unknown,
                      retry_after_s=exc.retry_after_s, message_code=code,
                      params={"store": where, "reason": exc.reason},
                      hint_items=[sentence(hint_code, seconds=str(exc.retry_after_s))])


def describe(exc: BaseException) -> tuple[int, dict[str, Any]] | None:
    """(HTTP status, body) the handlers above answer for an expected refusal; None for
    anything else (a 500). For callers outside HTTP that answer the same code and sentence
    (the OPC UA methods, backend/opcua/methods.py); pydantic errors as ``invalid_request``."""
    from pydantic import ValidationError

    if isinstance(exc, ApiError):
        return exc.status, exc.to_dict()
    if isinstance(exc, StoreUnavailable):
        return 503, store_unavailable_body(exc)
    if isinstance(exc, InvalidTransition):
        body = exc.to_dict()
        body.update(getattr(exc, "session_fields", None) or {})
        return 409, body
    if isinstance(exc, PdfRendererMissingError | PdfRenderError):
        return None
    if isinstance(exc, CalibError):
        return (413 if isinstance(exc, TooLargeError) else 422), _jsonable(exc.to_dict())
    if isinstance(exc, ValidationError):
        errors = [{"field": _field_path(e.get("loc", ())), "message": e.get("msg", "invalid")}
                  for e in exc.errors()]
        first = errors[0] if errors else {"field": "", "message": "invalid request"}
        return 422, error_body(
            "invalid_request",
            f"{first['field']}: {first['message']}" if first["field"] else first["message"],
            "see docs/api.md or /docs for the expected body", errors=errors)
    return None
