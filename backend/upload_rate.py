"""A token bucket per client for large uploads: a client that sends large bodies faster than
``rate_per_s`` (after a burst of ``burst``) is answered 429 ``upload_rate_limited`` with
``Retry-After`` at the headers — its body not read, the connection closed.

Large = over 1 MB by its Content-Length, or chunked (:func:`backend.http_limits.large_body`):
station uploads, bundle imports. A person in the wizard, or the CLI sending a folder one
station after another, stays far below the default (2 per second after 10 at once); a
client flooding uploads gets at most that many requests per second through to the routes,
whatever they are (refused 404s included): their cost for the server stays bounded and the
PLC's ``/transform`` keeps its CPU (docs/reliability.md §4). The client is its address
(``scope["client"]``): behind a reverse proxy every client shares the proxy's.
"""

from __future__ import annotations

import json
import math
import time

from calib_core.messages import sentence

from .errors import ApiError
from .http_limits import large_body

#: buckets kept at most (the full ones are dropped first: they hold no debt)
MAX_CLIENTS = 4096


class UploadRateLimited(ApiError):
    status = 429
    code = "upload_rate_limited"


def rate_limited(retry_after_s: int, rate_per_s: float, burst: int) -> UploadRateLimited:
    return UploadRateLimited(
        message_code="err_upload_rate",
        params={"burst": str(burst), "rate": f"{rate_per_s:g}"},
        hint_items=[sentence("hint_upload_rate", s=str(retry_after_s))],
        retry_after_s=retry_after_s, rate_per_s=rate_per_s, burst=burst)


class UploadRate:
    """ASGI: the per-client token bucket (see the module docstring); ``rate_per_s`` 0: off."""

    def __init__(self, app, *, rate_per_s: float = 2.0, burst: int = 10,
                 clock=time.monotonic) -> None:
        self.app = app
        self.rate = rate_per_s
        self.burst = burst
        self.clock = clock
        self.buckets: dict[str, tuple[float, float]] = {}  # client → (tokens, at)

    def take(self, client: str) -> float:
        """Spend a token of ``client``; 0 if it had one, else the seconds until it will."""
        now = self.clock()
        tokens, at = self.buckets.get(client, (float(self.burst), now))
        tokens = min(float(self.burst), tokens + (now - at) * self.rate)
        if tokens < 1.0:
            self.buckets[client] = (tokens, now)
            return (1.0 - tokens) / self.rate
        if len(self.buckets) >= MAX_CLIENTS and client not in self.buckets:
            self._prune(now)
        self.buckets[client] = (tokens - 1.0, now)
        return 0.0

    def _prune(self, now: float) -> None:
        full = [c for c, (t, at) in self.buckets.items()
                if t + (now - at) * self.rate >= self.burst]
        for c in full or list(self.buckets)[: len(self.buckets) // 2]:
            del self.buckets[c]

    async def __call__(self, scope, receive, send):
        if (self.rate <= 0 or scope["type"] != "http"
                or scope.get("method") not in ("POST", "PUT") or not large_body(scope)):
            return await self.app(scope, receive, send)
        client = (scope.get("client") or ("?", 0))[0]
        wait_s = self.take(client)
        if not wait_s:
            return await self.app(scope, receive, send)
        retry = max(1, math.ceil(wait_s))
        body = json.dumps(rate_limited(retry, self.rate, self.burst).to_dict()).encode()
        await send({"type": "http.response.start", "status": 429,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()),
                                (b"retry-after", str(retry).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})
