"""A lean path for ``POST /api/v1/transform``, the call a PLC makes at run time.

It answers the well-formed request (token right, points and tcp given as numbers, calibration
in the cache) straight from ASGI, skipping routing, dependency injection and pydantic. Anything
else — a bad body, a missing token, an unknown calibration, no tcp — is replayed unchanged
through the FastAPI route, so errors keep their one shape and their one place
(backend/errors.py). Both paths map with :func:`calib_core.transforms.base_from_camera`.
"""

from __future__ import annotations

import hmac
import json

from calib_core.session import MAX_COORD_MM
from calib_core.transforms import base_from_camera

PATH = "/api/v1/transform"
_ALLOWED = {"points", "tcp", "robot_id", "camera_id", "calibration_id", "calibration_name"}
_HEADERS = [(b"content-type", b"application/json")]


def _num(v) -> bool:
    # a real coordinate: not bool, finite, within ±MAX_COORD_MM (else the route explains)
    return (type(v) is float or type(v) is int) and -MAX_COORD_MM <= v <= MAX_COORD_MM


class TransformFastPath:
    def __init__(self, app, service, settings) -> None:
        self.app = app
        self.service = service
        self.token = settings.token.encode() if settings.token else None
        self.max_points = settings.max_transform_points

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["path"] != PATH or scope["method"] != "POST":
            return await self.app(scope, receive, send)
        chunks = []
        more = True
        while more:
            msg = await receive()
            if msg["type"] == "http.disconnect":
                return
            chunks.append(msg.get("body", b""))
            more = msg.get("more_body", False)
        body = b"".join(chunks)
        out = self._answer(scope, body)
        if out is not None:
            await send({"type": "http.response.start", "status": 200,
                        "headers": [*_HEADERS, (b"content-length", str(len(out)).encode())]})
            await send({"type": "http.response.body", "body": out})
            return
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    def _answer(self, scope, body: bytes) -> bytes | None:
        """The response body, or None to let the FastAPI route answer (and explain)."""
        if self.token is not None:
            auth = next((v for k, v in scope["headers"] if k == b"authorization"), None)
            if auth is None or not auth[:7].lower() == b"bearer " or not hmac.compare_digest(
                    auth[7:].strip(), self.token):
                return None
        try:
            req = json.loads(body)
        except (ValueError, RecursionError):
            return None
        if type(req) is not dict or not req.keys() <= _ALLOWED:
            return None
        points, tcp = req.get("points"), req.get("tcp")
        if type(points) is not list or len(points) > self.max_points or type(tcp) is not list:
            return None
        if len(tcp) != 3 or not all(_num(v) for v in tcp):
            return None
        for p in points:
            if type(p) is not list or len(p) != 3 or not all(_num(v) for v in p):
                return None
        ids = [req.get(k) for k in ("robot_id", "camera_id", "calibration_id",
                                    "calibration_name")]
        if not all(v is None or type(v) is str for v in ids[:2]) or not (
                ids[2] is None or type(ids[2]) is int) or not (
                ids[3] is None or type(ids[3]) is str):
            return None
        try:
            cal_id, robot_id, camera_id, camera2tool = self.service.transform_calibration(*ids)
        except Exception:  # not found, ambiguous, ...: the route says why
            return None
        base = base_from_camera(camera2tool, points, tcp).tolist() if points else []
        return json.dumps({"points_base": base, "calibration_id": cal_id, "robot_id": robot_id,
                           "camera_id": camera_id, "tcp": [float(v) for v in tcp],
                           "tcp_source": "request"}, separators=(",", ":"),
                          allow_nan=False).encode()
