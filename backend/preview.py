"""Live camera preview: what the camera would see now, with the detected circle centres.

Only the simulated rig can show it (it renders the image at the gantry's current TCP without
touching the capture's random stream, calib_core.simulate.SimRig.preview_image); a folder or
upload source has no live image, and :meth:`CameraPreview.frame` says so with a coded refusal.

CPU is bounded: one render at a time (a lock), the last frame cached per (TCP, board pose), and
after a render of d CPU seconds the next one starts no sooner than d·(1/:data:`CPU_SHARE` − 1)
later (at least :data:`MIN_GAP_S`): rendering takes at most that share of one core while the
gantry moves, and nothing while it stands still (however many pages poll). One render +
detection is ~0.19 s of CPU (728×544, measured), so a moving gantry gets a new frame every
~0.5 s.

A poll that comes sooner gets the cached frame; :meth:`CameraPreview.due_in_s` says how long
until a fresh one may be rendered, so the route can hold the poll until then (no second round
trip, and the frame it answers shows the latest TCP: benchmarks/preview_lag.py).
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

#: the share of one core the preview may render with while the gantry moves
CPU_SHARE = 0.4
#: the shortest pause between two renders (s), however fast a render was
MIN_GAP_S = 0.1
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

    def __init__(self, rig, source: str, cpu_share: float = CPU_SHARE,
                 min_gap_s: float = MIN_GAP_S) -> None:
        self.rig = rig  # backend.sim_rig.SimulatedRig, or None
        self.source = source
        self.cpu_share = float(cpu_share)
        self.min_gap_s = float(min_gap_s)
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self._next_render = 0.0  # time.monotonic() from which a new render may start
        self.renders = 0  # how many images were rendered (tests, /health)

    @property
    def available(self) -> bool:
        return self.rig is not None

    def _key(self) -> tuple[str, tuple[float, float, float]]:
        tcp = tuple(round(float(x), 3) for x in self.rig.tcp)
        pose = np.ascontiguousarray(self.rig.rig.board2base, dtype=float).tobytes()
        digest = hashlib.sha1(repr(tcp).encode() + pose).hexdigest()[:16]
        return digest, tcp

    def _check_available(self) -> None:
        if not self.available:
            raise Conflict(
                code="preview_unavailable", source=self.source,
                message_code="err_preview_unavailable", params={"source": self.source},
                hint_items=[sentence("hint_preview_capture")])

    def due_in_s(self) -> float:
        """Seconds until :meth:`frame` would render the current TCP: 0 when the cached frame
        shows it already, or a render may start now (no lock: a hint, never a wait on one)."""
        self._check_available()
        f = self._frame
        if f is None or f.etag == self._key()[0]:
            return 0.0
        return max(0.0, self._next_render - time.monotonic())

    def frame(self) -> Frame:
        """The frame for the gantry's current TCP (rendered now, or cached; see the module)."""
        self._check_available()
        with self._lock:  # one render at a time; the others wait and take its frame
            etag, tcp = self._key()
            f = self._frame
            if f is not None and (f.etag == etag or time.monotonic() < self._next_render):
                return f
            cpu0 = time.thread_time()
            self._frame = self._render(etag, tcp)
            # the pause that keeps rendering at cpu_share of a core: d·(1/share − 1), d in CPU
            # seconds (on a busy machine the render's wall time also counts others' work)
            d = time.thread_time() - cpu0
            gap = d * (1.0 / self.cpu_share - 1.0) if self.cpu_share > 0 else 0.0
            self._next_render = time.monotonic() + max(self.min_gap_s, gap)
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
