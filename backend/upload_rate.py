"""A token bucket per client for large uploads: a client that sends large bodies faster than
``rate_per_s`` (after a burst of ``burst``) is answered 429 ``upload_rate_limited`` with
``Retry-After`` at the headers — its body not read, the connection closed at once (no
lingering drain: a client sending the whole body first may see a reset after the answer).

Large = over 1 MB by its Content-Length, or chunked (:func:`backend.http_limits.large_body`):
station uploads, bundle imports. A person in the wizard, or the CLI sending a folder one
station after another, stays far below the default (2 per second after 10 at once); a
client flooding uploads gets at most that many requests per second through to the routes,
whatever they are (refused 404s included): their cost for the server stays bounded and the
PLC's ``/transform`` keeps its CPU (docs/reliability.md §4). The client is the TCP peer's
address; behind a reverse proxy or PLC gateway listed in ``--trusted-proxy``, the address its
forwarding header names (:mod:`backend.trusted_proxies`: only a trusted peer is believed).

Bundle imports (``POST /bundles``) are the most expensive request — a few seconds of
parsing, analysis, storage and solve each — so a client's imports also draw on a second
bucket, of *time*: it holds ``import_burst_s`` seconds, refills at ``import_share`` seconds
per second, and each import takes its own duration from it when it ends. An import is
refused (429 ``import_rate_limited``, ``Retry-After``) while the client's bucket is empty: one
client cannot keep the server importing all the time (with the defaults, after 30 s of
imports, at most a fifth of the time), and the PLC's ``/transform`` keeps its CPU.
"""

from __future__ import annotations

import json
import math
import time

from calib_core.messages import sentence

from .errors import ApiError
from .http_limits import BUNDLES_PATH, HARD_CLOSE, large_body
from .trusted_proxies import TrustedProxies

#: buckets kept at most (the full ones are dropped first: they hold no debt)
MAX_CLIENTS = 4096


class UploadRateLimited(ApiError):
    status = 429
    code = "upload_rate_limited"


class ImportRateLimited(ApiError):
    status = 429
    code = "import_rate_limited"


def import_limited(retry_after_s: int, share: float) -> ImportRateLimited:
    return ImportRateLimited(
        message_code="err_import_rate", params={"pct": f"{share * 100:.0f}"},
        hint_items=[sentence("hint_upload_rate", s=str(retry_after_s))],
        retry_after_s=retry_after_s, import_share=share)


def rate_limited(retry_after_s: int, rate_per_s: float, burst: int) -> UploadRateLimited:
    return UploadRateLimited(
        message_code="err_upload_rate",
        params={"burst": str(burst), "rate": f"{rate_per_s:g}"},
        hint_items=[sentence("hint_upload_rate", s=str(retry_after_s))],
        retry_after_s=retry_after_s, rate_per_s=rate_per_s, burst=burst)


class Buckets:
    """One bucket per client: it holds up to ``capacity`` and refills at ``rate_per_s``
    (tokens for the upload rate, seconds for the import time). At most :data:`MAX_CLIENTS`
    are kept; the full ones (no debt) are dropped first."""

    def __init__(self, capacity: float, rate_per_s: float) -> None:
        self.capacity = float(capacity)
        self.rate = rate_per_s
        self._level: dict[str, tuple[float, float]] = {}  # client → (level, at monotonic s)

    def __len__(self) -> int:
        return len(self._level)

    def level(self, client: str, now: float) -> float:
        """What ``client``'s bucket holds at ``now`` (full for a client not seen yet)."""
        value, at = self._level.get(client, (self.capacity, now))
        return min(self.capacity, value + (now - at) * self.rate)

    def set(self, client: str, value: float, now: float) -> None:
        if len(self._level) >= MAX_CLIENTS and client not in self._level:
            full = [c for c in self._level if self.level(c, now) >= self.capacity]
            for c in full or list(self._level)[: len(self._level) // 2]:
                del self._level[c]
        self._level[client] = (value, now)


#: margin added to an import's Retry-After, s: the bucket is just above 0 when the client
#: comes back, not just below it
RETRY_MARGIN_S = 0.5


class UploadRate:
    """ASGI: the per-client buckets (see the module docstring); ``rate_per_s`` 0 / ``import_share``
    0: that limit off."""

    def __init__(self, app, *, rate_per_s: float = 2.0, burst: int = 10,
                 import_share: float = 0.2, import_burst_s: float = 30.0,
                 trusted: TrustedProxies | None = None, clock=time.monotonic) -> None:
        self.app = app
        self.trusted = trusted or TrustedProxies()
        self.rate = rate_per_s
        self.burst = burst
        self.clock = clock
        self.buckets = Buckets(burst, rate_per_s)  # large bodies, tokens
        self.import_share = import_share
        self.import_buckets = Buckets(import_burst_s, import_share)  # import time, s

    def import_wait(self, client: str) -> float:
        """0 if ``client``'s import-time bucket has time left, else the seconds until it has."""
        left = self.import_buckets.level(client, self.clock())
        return 0.0 if left > 0 else -left / self.import_share + RETRY_MARGIN_S

    def charge_import(self, client: str, seconds: float) -> None:
        """Take an import's duration from ``client``'s import-time bucket (it may go below 0)."""
        now = self.clock()
        self.import_buckets.set(client, self.import_buckets.level(client, now) - seconds, now)

    def take(self, client: str) -> float:
        """Spend a token of ``client``; 0 if it had one, else the seconds until it will."""
        now = self.clock()
        tokens = self.buckets.level(client, now)
        if tokens < 1.0:
            self.buckets.set(client, tokens, now)
            return (1.0 - tokens) / self.rate
        self.buckets.set(client, tokens - 1.0, now)
        return 0.0

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope.get("method") not in ("POST", "PUT"):
            return await self.app(scope, receive, send)
        large = self.rate > 0 and large_body(scope)
        is_import = (self.import_share > 0 and scope.get("method") == "POST"
                     and scope.get("path") == BUNDLES_PATH)
        if not (large or is_import):  # /transform and the like: no key to work out
            return await self.app(scope, receive, send)
        client = self.client_of(scope)
        if large:
            wait_s = self.take(client)
            if wait_s:
                return await self._refuse(scope, send, rate_limited(
                    max(1, math.ceil(wait_s)), self.rate, self.burst))
        if not is_import:
            return await self.app(scope, receive, send)
        import_wait_s = self.import_wait(client)  # a bundle import, whatever its size
        if import_wait_s:
            return await self._refuse(scope, send, import_limited(
                max(1, math.ceil(import_wait_s)), self.import_share))
        t0 = self.clock()
        try:
            return await self.app(scope, receive, send)
        finally:
            self.charge_import(client, self.clock() - t0)

    def client_of(self, scope) -> str:
        """The bucket key of a request: its client's address (module docstring)."""
        peer = (scope.get("client") or (None, 0))[0]
        return self.trusted.client_key(peer, scope.get("headers") or ())

    async def _refuse(self, scope, send, error: ApiError) -> None:
        """The 429 of ``error`` at the headers, the connection closed at once after it."""
        retry = error.fields.get("retry_after_s", 1)
        # over its rate: closed at once after the answer, no lingering drain of the body
        # (backend.http_limits.HARD_CLOSE): a flood must not buy itself a graceful close
        scope[HARD_CLOSE] = True
        body = json.dumps(error.to_dict()).encode()
        await send({"type": "http.response.start", "status": 429,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()),
                                (b"retry-after", str(retry).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})
