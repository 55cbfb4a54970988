"""Live camera preview: what the camera would see now, with the detected circle centres.

Only the simulated rig can show it (it renders the image at the gantry's current TCP without
touching the capture's random stream, calib_core.simulate.SimRig.preview_image); a folder or
upload source has no live image, and :meth:`CameraPreview.frame` says so with a coded refusal.

CPU is bounded: one render at a time (a lock), the last frame cached per (TCP, board pose), and
at most one new render per :data:`MIN_INTERVAL_S` — a poll that comes sooner gets the cached
frame, whatever the TCP. One render + detection takes ~0.19 s of CPU (728×544, measured), so the
preview costs at most ~20 % of a core while the gantry moves, and nothing while it stands
still (however many pages poll).
"""

from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np

from calib_core.detect import detect_grid
from calib_core.errors import InternalError
from calib_core.messages import sentence

from .errors import Conflict

#: a new render at most this often (s); sooner polls get the cached frame
MIN_INTERVAL_S = 1.0
JPEG_QUALITY = 80


@dataclass(frozen=True)
class Frame:
    """One preview frame: JPEG bytes, the key it was rendered for (ETag) and what was found."""

    jpeg: bytes
    etag: str
    tcp: tuple[float, float, float]
    found: int  # circles found and labelled (0 when the grid was not found)
    expected: int
    rendered_at: float  # time.time()


class CameraPreview:
    """Preview frames of the server's camera source (``sim`` only)."""

    def __init__(self, rig, source: str, min_interval_s: float = MIN_INTERVAL_S) -> None:
        self.rig = rig  # backend.sim_rig.SimulatedRig, or None
        self.source = source
        self.min_interval_s = float(min_interval_s)
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self._last_render = 0.0  # time.monotonic()
        self.renders = 0  # how many images were rendered (tests, /health)

    @property
    def available(self) -> bool:
        return self.rig is not None

    def _key(self) -> tuple[str, tuple[float, float, float]]:
        tcp = tuple(round(float(x), 3) for x in self.rig.tcp)
        pose = np.ascontiguousarray(self.rig.rig.board2base, dtype=float).tobytes()
        digest = hashlib.sha1(repr(tcp).encode() + pose).hexdigest()[:16]
        return digest, tcp

    def frame(self) -> Frame:
        """The frame for the gantry's current TCP (rendered now, or cached; see the module)."""
        if not self.available:
            raise Conflict(
                code="preview_unavailable", source=self.source,
                message_code="err_preview_unavailable", params={"source": self.source},
                hint_items=[sentence("hint_preview_capture")])
        with self._lock:  # one render at a time; the others wait and take its frame
            etag, tcp = self._key()
            f = self._frame
            if f is not None and (f.etag == etag or
                                  time.monotonic() - self._last_render < self.min_interval_s):
                return f
            self._frame = self._render(etag, tcp)
            self._last_render = time.monotonic()
            return self._frame

    def _render(self, etag: str, tcp) -> Frame:
        image = self.rig.rig.preview_image(np.asarray(tcp, float))
        board = self.rig.board
        det = detect_grid(image, board)
        bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        found = 0
        if det.found and det.centres_px is not None:
            found = len(det.centres_px)
            r = max(3, int(round(0.25 * (det.blob_diameter_px or (12, 12, 12))[1])))
            for u, v in np.asarray(det.centres_px, float):
                cv2.circle(bgr, (int(round(u)), int(round(v))), r, (60, 200, 60), 2,
                           cv2.LINE_AA)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 BGR image
            # internal: bgr is the uint8 (H, W, 3) image built above from a checked capture,
            # which cv2.imencode(".jpg") always encodes; no input reaches this line
            raise InternalError("JPEG encoding failed")
        self.renders += 1
        return Frame(buf.tobytes(), etag, tcp, found, board.count, time.time())
