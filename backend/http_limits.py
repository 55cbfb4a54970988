"""Connection and upload limits the framework does not give: header and body read timeouts,
a cap on header size, and a cap on concurrent large uploads.

- :class:`GuardedHttpToolsProtocol` — uvicorn's httptools protocol, plus: the request head
  (request line + headers) must arrive within ``header_timeout_s`` of the connection (or of
  the first byte of the next keep-alive request) and within ``max_header_bytes``; otherwise
  the server answers 408 / 431 and closes. Without it a slow-loris client holds a
  connection for ever (uvicorn arms its keep-alive timer only after a response).
- :class:`BodyDeadline` — ASGI: each body chunk must come within ``body_idle_timeout_s``
  and the whole body within ``body_timeout_s(length)`` = 30 s + length / ``body_min_rate``
  (at most 1 h); else 408 and the request is dropped. Only while the body is being read:
  a route waiting for a disconnect (the SSE stream) is not timed.
- :class:`UploadSlots` — ASGI: at most ``max_concurrent_uploads`` request bodies over 1 MB
  (or chunked) in flight, and one bundle import; one more is answered 503 ``busy_uploads``
  with ``Retry-After`` at once, before its body is read. Memory for uploads is then bounded
  by slots × the body caps (docs/reliability.md). The counts are a :class:`SlotCounter`
  shared with the station routes, which take their slot themselves after the checks that
  need no body (session, revision, state: backend/routers/stations.py), so that an upload
  to an unknown session is a 404, not a 503 to retry.
- A response sent before a large request body was read (any refusal at the headers) carries
  ``Connection: close`` (:class:`BodyDeadline`), and the connection is then closed
  *lingering* (:class:`_LingeringTransport`): the server half-closes after the answer and
  discards what is still coming of the body for at most ``linger_s`` (``linger_idle_s``
  without a byte), without parsing or storing it, then closes. All lingering connections of
  the process share one drain budget (:class:`_DrainBudget`, ``drain_bytes_per_s``): a
  flood of refused bodies costs the event loop a bounded, small share of a core (reading
  stops when the budget is spent and resumes at the next 0.1 s window). A plain close with unread
  bytes would make the kernel reset the connection, and a client that sends its whole body
  before reading (Python's http.client, most gateways) would get "connection reset" instead
  of the answer; the time bound keeps a client from holding the connection with it.
"""

from __future__ import annotations

import asyncio
import json
import logging
import re
from contextlib import contextmanager

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from calib_core.messages import sentence

from .errors import ApiError

log = logging.getLogger("gantrycal.backend.limits")

LARGE_BODY_BYTES = 1024 * 1024
#: set in a request's ASGI scope to close its connection at once after the answer, without a
#: lingering drain of the unread body (the per-client upload rate limit sets it)
HARD_CLOSE = "gantrycal.hard_close"
BUNDLES_PATH = "/api/v1/bundles"
#: the station upload routes: they take their upload slot themselves (after their checks)
STATION_UPLOAD_PATH = re.compile(r"^/api/v1/sessions/[^/]+/(?:verification/)?stations/[^/]+$")


def large_body(scope) -> bool:
    """A request body over :data:`LARGE_BODY_BYTES` by its Content-Length, or chunked."""
    chunked = False
    for k, v in scope.get("headers", ()):
        if k == b"content-length":
            try:
                return int(v) > LARGE_BODY_BYTES
            except ValueError:
                return True
        if k == b"transfer-encoding" and b"chunked" in v.lower():
            chunked = True
    return chunked


def _error_bytes(code: str, message: str, hint: str) -> bytes:
    return json.dumps({"code": code, "message": message, "hint": hint}).encode()


class _DrainBudget:
    """Bytes the lingering connections of one process may discard per 0.1 s window."""

    window_s = 0.1

    def __init__(self, bytes_per_s: float) -> None:
        self.per_window = bytes_per_s * self.window_s
        self.window_end = 0.0
        self.used = 0

    def spend(self, now: float, n: int) -> float:
        """Count ``n`` discarded bytes; 0, or the seconds to pause reading (budget spent)."""
        if now >= self.window_end:
            self.window_end, self.used = now + self.window_s, 0
        self.used += n
        return 0.0 if self.used < self.per_window else self.window_end - now


class _LingeringTransport:
    """The connection's transport as uvicorn sees it. ``close()`` while a large request body
    is still arriving closes lingering (see the module docstring); everything else is the
    real transport's."""

    def __init__(self, transport, protocol: GuardedHttpToolsProtocol) -> None:
        self._transport = transport
        self._protocol = protocol

    def close(self) -> None:
        if not self._protocol._linger():
            self._transport.close()

    def is_closing(self) -> bool:
        return self._protocol._lingering or self._transport.is_closing()

    def __getattr__(self, name):
        return getattr(self._transport, name)


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with a deadline and a size cap on the request head, and a
    lingering close after an answer given before the request's body was read."""

    header_timeout_s = 10.0
    max_header_bytes = 64 * 1024
    linger_s = 10.0
    linger_idle_s = 2.0
    drain_bytes_per_s = 32 * 1024 * 1024
    _drain: _DrainBudget | None = None  # shared by every connection of the process

    def connection_made(self, transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._raw_transport = transport
        self.transport = _LingeringTransport(transport, self)
        self._head_timer = None
        self._head_bytes = 0
        self._lingering = False
        self._linger_deadline = None  # closes after linger_s in all
        self._linger_idle = None  # closes after linger_idle_s without a byte (or resumes)
        self._arm_head()

    def _linger(self) -> bool:
        """Start a lingering close if a large request body is still arriving; False if the
        connection should simply close."""
        cycle = getattr(self, "cycle", None)
        raw = self._raw_transport
        if self._lingering:
            return True
        if (cycle is None or not cycle.more_body or not large_body(cycle.scope)
                or cycle.scope.get(HARD_CLOSE) or raw.is_closing() or not raw.can_write_eof()):
            return False
        cls = type(self)
        if cls._drain is None:
            cls._drain = _DrainBudget(cls.drain_bytes_per_s)
        self._lingering = True
        self._disarm_head()
        raw.write_eof()  # the answer, then FIN: the client reads it to EOF
        raw.resume_reading()  # uvicorn may have paused reading at its high-water mark
        self._linger_deadline = self.loop.call_later(self.linger_s, raw.close)
        self._linger_idle = self.loop.call_later(self.linger_idle_s, raw.close)
        return True

    def _drain_resume(self) -> None:
        raw = self._raw_transport
        if not raw.is_closing():
            raw.resume_reading()
            self._linger_idle = self.loop.call_later(self.linger_idle_s, raw.close)

    def eof_received(self) -> bool | None:
        if self._lingering:  # the client is done sending: nothing left to discard
            self._raw_transport.close()
            return None
        return super().eof_received()

    def _arm_head(self) -> None:
        if getattr(self, "_head_timer", None) is None:
            self._head_bytes = 0
            self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_late)

    def _disarm_head(self) -> None:
        if getattr(self, "_head_timer", None) is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _refuse(self, status: bytes, body: bytes) -> None:
        self._disarm_head()
        if self.transport.is_closing():
            return
        self.transport.write(b"HTTP/1.1 " + status + b"\r\ncontent-type: application/json\r\n"
                             b"content-length: " + str(len(body)).encode() +
                             b"\r\nconnection: close\r\n\r\n" + body)
        self.transport.close()

    def _head_late(self) -> None:
        self._head_timer = None
        log.info("closing a connection whose request head took over %.0f s",
                 self.header_timeout_s)
        self._refuse(b"408 Request Timeout", _error_bytes(
            "header_timeout", f"the request headers did not arrive within "
            f"{self.header_timeout_s:g} s", "send the whole request head at once"))

    def data_received(self, data: bytes) -> None:
        if self._lingering:  # the rest of a refused body: discarded, the idle timer re-armed
            self._linger_idle.cancel()
            pause = type(self)._drain.spend(self.loop.time(), len(data))
            if pause:
                self._raw_transport.pause_reading()
                self._linger_idle = self.loop.call_later(pause, self._drain_resume)
            else:
                self._linger_idle = self.loop.call_later(self.linger_idle_s,
                                                         self._raw_transport.close)
            return
        if self._head_timer is not None:
            self._head_bytes += len(data)
            if self._head_bytes > self.max_header_bytes + 1024 * 1024:
                # far past the cap with no head parsed yet (a body may share the chunk)
                self._refuse(b"431 Request Header Fields Too Large", _error_bytes(
                    "headers_too_large", f"the request head is over {self.max_header_bytes} "
                    "bytes", "send fewer or shorter headers"))
                return
        super().data_received(data)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._arm_head()  # a keep-alive request: its head is timed again

    def on_header(self, name: bytes, value: bytes) -> None:
        self._head_size = getattr(self, "_head_size", 0) + len(name) + len(value)
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        size, self._head_size = getattr(self, "_head_size", 0), 0
        self._disarm_head()
        if size + len(self.url) > self.max_header_bytes:
            self._refuse(b"431 Request Header Fields Too Large", _error_bytes(
                "headers_too_large", f"the request head is over {self.max_header_bytes} bytes",
                "send fewer or shorter headers"))
            return
        super().on_headers_complete()

    def connection_lost(self, exc) -> None:
        self._disarm_head()
        for t in (getattr(self, "_linger_deadline", None), getattr(self, "_linger_idle", None)):
            if t is not None:
                t.cancel()
        super().connection_lost(exc)


class _BodyTimeout(Exception):
    pass


class BodyDeadline:
    """Time limits on reading a request body (see the module docstring)."""

    def __init__(self, app, *, idle_timeout_s: float = 10.0, min_rate_bps: float = 256 * 1024,
                 base_timeout_s: float = 30.0, max_timeout_s: float = 3600.0) -> None:
        self.app = app
        self.idle = idle_timeout_s
        self.rate = min_rate_bps
        self.base = base_timeout_s
        self.cap = max_timeout_s

    def body_timeout_s(self, length: int | None) -> float:
        if length is None:
            return self.cap
        return min(self.base + length / self.rate, self.cap)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = None
        for k, v in scope.get("headers", ()):
            if k == b"content-length":
                try:
                    length = int(v)
                except ValueError:
                    pass
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.body_timeout_s(length)
        done = timed_out = started = False
        large = large_body(scope)

        async def timed_receive():
            nonlocal done, timed_out
            if done:
                return await receive()  # after the body: e.g. waiting for a disconnect
            left = deadline - loop.time()
            try:
                msg = await asyncio.wait_for(receive(), max(0.0, min(self.idle, left)))
            except TimeoutError:
                timed_out = True
                raise _BodyTimeout from None
            if msg["type"] != "http.request" or not msg.get("more_body", False):
                done = True
            return msg

        async def send_408():
            nonlocal started
            started = True
            log.info("dropping %s %s: the body was not read in time", scope.get("method"),
                     scope.get("path"))
            body = _error_bytes("body_timeout", "the request body did not arrive in time "
                                f"(each part within {self.idle:g} s, the whole at "
                                f"{self.rate / 1024:.0f} KB/s or faster)",
                                "check the network and send the body again")
            await send({"type": "http.response.start", "status": 408,
                        "headers": [(b"content-type", b"application/json"),
                                    (b"content-length", str(len(body)).encode()),
                                    (b"connection", b"close")]})
            await send({"type": "http.response.body", "body": body})

        async def guarded_send(msg):
            # the framework turns a failing body read into its own 400: answer 408 instead
            nonlocal started
            if timed_out:
                if not started:
                    await send_408()
                return
            if msg["type"] == "http.response.start":
                started = True
                if large and not done and not any(k.lower() == b"connection"
                                                  for k, _ in msg.get("headers", ())):
                    # answered before its large body was read (a refusal at the headers):
                    # close after the answer rather than receive a body nobody reads
                    msg = {**msg, "headers": [*msg.get("headers", ()),
                                              (b"connection", b"close")]}
            await send(msg)

        try:
            await self.app(scope, timed_receive, guarded_send)
        except _BodyTimeout:
            if not started:
                await send_408()


class BusyUploads(Exception):
    """No upload slot free (answered 503 ``busy_uploads``, see :func:`busy_uploads`)."""

    def __init__(self, kind: str, limit: int) -> None:
        super().__init__(f"{kind}: {limit} in flight")
        self.kind, self.limit = kind, limit


class UploadsBusy(ApiError):
    status = 503
    code = "busy_uploads"


def busy_uploads(e: BusyUploads) -> UploadsBusy:
    """The 503 refusal (the handler adds ``Retry-After``): its sentence names the limit."""
    return UploadsBusy(limit=e.limit, params={"limit": str(e.limit)},
                       message_code="err_busy_bundles" if e.kind == "bundles"
                       else "err_busy_uploads", hint_items=[sentence("hint_retry_seconds")])


class SlotCounter:
    """Large request bodies in flight by kind (``uploads``, ``bundles``) against their caps.

    :meth:`take` checks and counts in one step with no ``await`` between: on the one event
    loop no other request can take the same slot in between.
    """

    def __init__(self, max_uploads: int = 2, max_bundles: int = 1) -> None:
        self.caps = {"uploads": max_uploads, "bundles": max_bundles}
        self.in_flight = {"uploads": 0, "bundles": 0}

    def take(self, kind: str) -> None:
        """Count one more ``kind`` body in flight, or raise :class:`BusyUploads`."""
        if self.in_flight[kind] >= self.caps[kind]:
            raise BusyUploads(kind, self.caps[kind])
        self.in_flight[kind] += 1

    def release(self, kind: str) -> None:
        self.in_flight[kind] -= 1

    @contextmanager
    def held(self, scope, kind: str = "uploads"):
        """A slot for the request of ``scope`` while the block runs, if its body is large;
        raises the 503 ``busy_uploads`` :class:`~backend.errors.ApiError` when none is free."""
        if not large_body(scope):
            yield
            return
        try:
            self.take(kind)
        except BusyUploads as e:
            raise busy_uploads(e) from None
        try:
            yield
        finally:
            self.release(kind)


class UploadSlots:
    """At most N large request bodies at once, and one bundle import (503 beyond); the
    station upload routes take their slot themselves (:data:`STATION_UPLOAD_PATH`)."""

    def __init__(self, app, *, slots: SlotCounter) -> None:
        self.app = app
        self.slots = slots

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope.get("method") not in ("POST", "PUT"):
            return await self.app(scope, receive, send)
        kind = "bundles" if scope["path"] == BUNDLES_PATH else "uploads"
        if kind == "uploads" and (not large_body(scope) or (
                scope["method"] == "PUT" and STATION_UPLOAD_PATH.match(scope["path"]))):
            return await self.app(scope, receive, send)
        try:
            self.slots.take(kind)
        except BusyUploads as e:
            body = json.dumps(busy_uploads(e).to_dict()).encode()
            await send({"type": "http.response.start", "status": 503,
                        "headers": [(b"content-type", b"application/json"),
                                    (b"content-length", str(len(body)).encode()),
                                    (b"retry-after", b"2"), (b"connection", b"close")]})
            await send({"type": "http.response.body", "body": body})
            return
        try:
            await self.app(scope, receive, send)
        finally:
            self.slots.release(kind)


def uvicorn_options(settings) -> dict:
    """Keyword arguments for ``uvicorn.run``/``uvicorn.Config`` that apply these limits."""
    GuardedHttpToolsProtocol.header_timeout_s = settings.header_timeout_s
    # uvicorn's own X-Forwarded-For handling is off: it believes 127.0.0.1 and ::1 by
    # default, so any local process could pick its bucket; backend/trusted_proxies.py decides
    return {"http": GuardedHttpToolsProtocol, "timeout_keep_alive": 5, "proxy_headers": False,
            "h11_max_incomplete_event_size": GuardedHttpToolsProtocol.max_header_bytes}
